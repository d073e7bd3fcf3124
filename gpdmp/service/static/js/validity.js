// Validity: where a model version, predicting with one method, was tested valid, as bars along
// the chosen task component (successes / trials per task; full green = every trial succeeded),
// like the paper's Figs. 3, 5 and 6; for a task of several components also as points in the
// task plane. Evaluations come from GET /model/validity (gpdmp-worker validate).
import { api, apiAll } from "./api.js";
import { $, h, num, when } from "./dom.js";
import { axisComponent, planeComponents, taskRanges } from "./primitives.js";
import { bars, plot, spaced, xyPoints } from "./plot.js";
import * as task from "./task.js";

const VALID = "#23913a";
const PARTIAL = "#e0a030";
let evaluations = [];
const models = new Map();  // "skill@version" -> Promise<GET /model>, for the task bounds

export function init(state) {
  $("#validity-select").addEventListener("change", () => show(state));
}

export function configure(state) {
  $("#plot-validity-plane").hidden = state.components.length < 2;
}

export async function load(state) {
  evaluations = await apiAll("/model/validity", { skill: state.skill.name });
  const select = $("#validity-select");
  const kept = select.value;
  select.replaceChildren(...[...evaluations].reverse().map((e) => h("option", { value: e.id },
    `v${e.version} · ${e.method} · ${e.results.length} tasks · ${when(e.created_at)}`)));
  select.disabled = !evaluations.length;
  // Default: the newest evaluation of the current version, else the newest of any.
  const current = [...evaluations].reverse().find((e) => e.version === state.version);
  if (evaluations.some((e) => String(e.id) === kept)) select.value = kept;
  else if (current ?? evaluations.at(-1)) select.value = String((current ?? evaluations.at(-1)).id);
  await show(state);
}

function modelOf(state, version) {
  const key = `${state.skill.name}@${version}`;
  if (!models.has(key)) models.set(key, api("/model", { params: { skill: state.skill.name, version } }));
  return models.get(key);
}

export async function show(state) {
  const chosen = evaluations.find((e) => String(e.id) === $("#validity-select").value);
  const along = axisComponent(state);
  const at = (r) => task.valueOf(r.task, along);
  const note = $("#validity-note");
  if (!chosen) {
    note.textContent = "No validity evaluations yet: `gpdmp-worker validate` measures and posts them.";
  } else {
    const valid = chosen.results.filter((r) => r.valid).map((r) => task.text(state, r.task, num));
    const where = state.components.length > 1 ? valid.map((v) => `(${v})`) : valid;
    note.textContent = `model v${chosen.version}, method ${chosen.method}, perturbation stream `
      + `${chosen.seed}: valid (every trial succeeded) at ${where.length ? where.join(", ") : "no task"}`;
  }
  const results = chosen ? [...chosen.results].sort((a, b) => at(a) - at(b)) : [];
  const modelOut = chosen ? await modelOf(state, chosen.version) : null;
  // A task not run (unsafe: trials 0) is not valid: drawn at 0, not as 0 / 0.
  const rate = (r) => (r.trials > 0 ? r.successes / r.trials : 0);
  const fraction = (keep) => results.map((r) => (keep(r) ? rate(r) : null));
  const label = task.withUnit(along);
  plot("validity", $("#plot-validity"), {
    key: `validity-${along.key}`,
    height: 200,
    series: [{ label, value: (u, v) => num(v) },
      { label: "valid", fill: VALID, stroke: VALID, paths: bars(), points: { show: false } },
      { label: "not valid", fill: PARTIAL, stroke: PARTIAL, paths: bars(), points: { show: false } }],
    axes: [{ label }, { label: "successes / trials" }],
    scales: { x: { range: state.axes[along.key] }, y: { range: [0, 1] } },
    ranges: modelOut ? taskRanges(along, modelOut) : [],
  }, [results.map(at), fraction((r) => r.valid), fraction((r) => !r.valid)]);
  plane(state, results);
  overview(state, chosen?.method ?? state.defaultMethod);
}

// The spacing of a grid's values along one axis: the smallest gap between distinct values, or
// a twentieth of the axis for a single value.
function spacing(values, [lo, hi]) {
  const sorted = [...new Set(values)].sort((a, b) => a - b);
  const gaps = sorted.slice(1).map((v, i) => v - sorted[i]);
  return gaps.length ? Math.min(...gaps) : (hi - lo) / 20;
}

// The chosen evaluation in the task plane as a heat map: a cell per task tried, coloured by its
// successes / trials (red 0, yellow 0.5, green 1), and a dot on it, green where valid.
function plane(state, results) {
  if (state.components.length < 2) return;
  const [cx, cy] = planeComponents(state);
  const pairs = (keep) => {
    const kept = results.filter(keep);
    return [kept.map((r) => task.valueOf(r.task, cx)), kept.map((r) => task.valueOf(r.task, cy))];
  };
  const xs = results.map((r) => task.valueOf(r.task, cx));
  const ys = results.map((r) => task.valueOf(r.task, cy));
  const w = spacing(xs, state.axes[cx.key]);
  const height = spacing(ys, state.axes[cy.key]);
  const cells = results.map((r, i) => ({ x: xs[i], y: ys[i], w, h: height, value: r.trials > 0 ? r.successes / r.trials : 0 }));
  const facets = [{ scale: "x", auto: false }, { scale: "y", auto: false }];
  plot("validity-plane", $("#plot-validity-plane"), {
    key: `plane-${cx.key}-${cy.key}`,
    mode: 2,
    title: `tested in the task plane: cell colour = successes / trials (red 0, green 1); green dot = valid`,
    height: 240,
    cells,
    series: [{}, { label: "valid", stroke: VALID, fill: VALID, facets, paths: xyPoints, points: { size: 11 } },
      { label: "not valid", stroke: PARTIAL, fill: PARTIAL, facets, paths: xyPoints, points: { size: 11 } }],
    axes: [{ label: task.withUnit(cx) }, { label: task.withUnit(cy), size: 60 }],
    scales: { x: { range: state.axes[cx.key] }, y: { range: state.axes[cy.key] } },
  }, [null, pairs((r) => r.valid), pairs((r) => !r.valid)]);
}

// Every version's evaluations with the chosen method at once: a dot per (task, version) tried,
// green where valid, so the validity range's growth over versions is visible.
function overview(state, method) {
  const along = axisComponent(state);
  const pairs = { valid: [[], []], tried: [[], []] };
  for (const e of evaluations.filter((x) => x.method === method)) {
    for (const r of e.results) {
      const into = pairs[r.valid ? "valid" : "tried"];
      into[0].push(task.valueOf(r.task, along));
      into[1].push(e.version);
    }
  }
  const versions = evaluations.map((e) => e.version);
  // A tick and a label at each version shown (as many as fit: `spaced`), not round numbers.
  const shown = [...new Set([...pairs.valid[1], ...pairs.tried[1]])].sort((a, b) => a - b);
  const facets = [{ scale: "x", auto: false }, { scale: "y", auto: false }];
  plot("validity-versions", $("#plot-validity-versions"), {
    key: `versions-${along.key}-${shown.join(",")}`,  // its ticks are the versions shown
    mode: 2,
    title: `where each version was tested (method ${method}): green = valid`,
    height: 200,
    series: [{}, { label: "valid", stroke: VALID, fill: VALID, facets, paths: xyPoints, points: { size: 9 } },
      { label: "not valid", stroke: "#bbb", fill: "#ddd", facets, paths: xyPoints, points: { size: 7 } }],
    axes: [{ label: task.withUnit(along) },
      { label: "model version", splits: () => shown,
        values: (u, splits, axisIdx) => spaced(u, splits, axisIdx, splits.map((v) => `v${v}`)) }],
    scales: { x: { range: state.axes[along.key] }, y: { range: [Math.min(0, ...versions) + 0.5, Math.max(1, ...versions) + 0.5] } },
  }, [null, pairs.valid, pairs.tried]);
}
