// Campaigns (POST /campaigns, gpdmp-worker campaign start): the task axis with the chosen tasks
// numbered in order (a dot per learn step at its task, at the height of its step number), the
// coverage after each step as a green bar on that step's row and the range to cover shaded; the
// rollouts each step spent by kind; a table of the steps with their reasons. Shown only where
// the service's OpenAPI lists /campaigns; polled while the chosen campaign runs.
import { api, apiAll } from "./api.js";
import { $, fill, h, num, when } from "./dom.js";
import { ACCENT, bars, plot, xyPoints } from "./plot.js";

const ACTIVE_MS = 2000;
const IDLE_MS = 10000;
const KINDS = [["exploration", "#1f63b4"], ["stop_test", "#e0a030"], ["validation", "#23913a"]];
const RANGE = "rgba(31, 99, 180, 0.10)";

let enabled = false;
let stateRef = null;
let timer = null;

export function init(state, available) {
  enabled = available;
  stateRef = state;
  $("#campaigns-panel").hidden = !available;
  if (available) $("#campaign-select").addEventListener("change", () => show());
}

export function configure() {
  if (enabled) schedule(0);
}

function schedule(ms) {
  clearTimeout(timer);
  timer = setTimeout(poll, ms);
}

async function poll() {
  let running = false;
  try {
    const items = await apiAll("/campaigns", { skill: stateRef.skill.name }, { limit: 100 });
    const select = $("#campaign-select");
    const kept = select.value;
    select.replaceChildren(...[...items].reverse().map((c) => h("option", { value: c.id },
      `#${c.id} · ${c.plan} · ${c.status} · ${when(c.created_at)}`)));
    select.disabled = !items.length;
    if (items.some((c) => String(c.id) === kept)) select.value = kept;
    running = (await show())?.status === "running";
  } catch (error) {
    $("#campaign-note").textContent = `campaigns: ${error.message}`;
  }
  schedule(running ? ACTIVE_MS : IDLE_MS);
}

const text = (range) => (range ? Object.entries(range).map(([k, [lo, hi]]) => `${k} ${num(lo)}-${num(hi)}`).join(", ") : "none");

async function show() {
  const id = $("#campaign-select").value;
  const note = $("#campaign-note");
  if (!id) {
    note.textContent = "No campaigns yet: gpdmp-worker campaign start --range length=0.30:0.45";
    fill($("#campaign-steps tbody"), []);
    return null;
  }
  const c = await api(`/campaigns/${id}`);
  const r = c.rollouts;
  note.textContent = `${c.status}${c.error ? ` (${c.error})` : ""}: ${c.plan} plan over ${text(c.range)}, `
    + `coverage ${text(c.coverage)}${c.coverage_version ? ` (model v${c.coverage_version})` : ""}; `
    + `${r.total} of ${c.budget} rollouts (${r.exploration} exploration, ${r.stop_test} stop-test, `
    + `${r.validation} validation), ${c.workers} worker(s)`;
  const [name] = Object.keys(c.range);  // the first task parameter: the axis
  const [lo, hi] = c.range[name];
  const learned = c.steps.filter((s) => s.kind === "learn");
  const pad = (hi - lo) * 0.05;
  const cells = c.steps.filter((s) => s.coverage?.[name]).map((s) => {
    const [a, b] = s.coverage[name];
    return { x: (a + b) / 2, y: s.position, w: Math.max(b - a, (hi - lo) / 200), h: 0.5, value: 1 };
  });
  const facets = [{ scale: "x", auto: false }, { scale: "y", auto: false }];
  plot("campaign-tasks", $("#plot-campaign-tasks"), {
    key: `campaign-tasks-${name}`,
    mode: 2,
    title: `chosen tasks by step (dots), coverage after each step (green), range to cover (shaded)`,
    height: 240,
    cells,
    ranges: [{ from: lo, to: hi, color: RANGE }],
    series: [{}, { label: "learned at", stroke: ACCENT, fill: ACCENT, facets, paths: xyPoints, points: { size: 9 } }],
    axes: [{ label: name }, { label: "step", incrs: [1, 2, 5, 10, 20, 50] }],
    scales: { x: { range: [lo - pad, hi + pad] }, y: { range: [0.5, Math.max(1, c.steps.length) + 0.5] } },
  }, [null, [learned.map((s) => s.task[name]), learned.map((s) => s.position)]]);
  // Stacked: each kind's bar drawn from 0 to its cumulative sum, the tallest first (behind).
  const stacked = KINDS.map((_, k) => c.steps.map((s) => KINDS.slice(k).reduce((sum, [kind]) => sum + s.rollouts[kind], 0)));
  plot("campaign-rollouts", $("#plot-campaign-rollouts"), {
    key: "campaign-rollouts",
    title: "rollouts per step by kind (stacked)",
    height: 180,
    series: [{ label: "step" }, ...KINDS.map(([kind, colour]) => ({
      label: kind.replace("_", "-"), fill: colour, stroke: colour, paths: bars(), points: { show: false } }))],
    axes: [{ label: "step" }, { label: "rollouts" }],
    scales: { x: { range: [0.5, Math.max(1, c.steps.length) + 0.5] } },
  }, [c.steps.map((s) => s.position), ...stacked]);
  fill($("#campaign-steps tbody"), c.steps.map((s) => h("tr", {},
    h("td", {}, s.position), h("td", {}, s.kind),
    h("td", {}, s.kind === "learn" ? num(s.task[name]) : `v${s.version ?? "?"}`),
    h("td", {}, h("a", { href: "#jobs-panel", dataset: { job: s.job_id } }, `${s.job_id}`), ` ${s.job_status}`),
    h("td", {}, `${s.rollouts.exploration} / ${s.rollouts.stop_test} / ${s.rollouts.validation}`),
    h("td", {}, s.score ? s.score.toExponential(2) : "-"),
    h("td", {}, text(s.coverage)), h("td", { class: "reason" }, s.reason))));
  return c;
}
