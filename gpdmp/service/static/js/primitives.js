// Primitives along the task axis: a plot (reward over the task parameter; retracted ones grey)
// with the model's task bounds and the skill's nominal range shaded, and a table.
import { $, fill, h, num } from "./dom.js";
import { GREY, METHOD_COLORS, plot, redraw } from "./plot.js";

export const NOMINAL_COLOR = "rgba(35, 145, 58, 0.10)";
export const BOUNDS_COLOR = "rgba(31, 99, 180, 0.14)";
const MARKER = "#333";

// The model version's task bounds for the task parameter ([lo, hi]) or null.
export function taskBounds(modelOut, param) {
  const bounds = modelOut?.task_bounds?.[param.name];
  return Array.isArray(bounds) && typeof bounds[0] === "number" ? bounds : null;
}

export function taskRanges(state, modelOut = state.model) {
  const ranges = [];
  if (state.param.nominal) ranges.push({ from: state.param.nominal[0], to: state.param.nominal[1], color: NOMINAL_COLOR });
  const fitted = taskBounds(modelOut, state.param);
  if (fitted) ranges.push({ from: fitted[0], to: fitted[1], color: BOUNDS_COLOR });
  return ranges;
}

const taskOf = (state, p) => p.task[state.param.name];

function jobCell(p) {
  if (p.job_id === null || p.job_id === undefined) return "-";
  // With the job queue, the link opens the job in the jobs panel.
  return h("a", { href: `#job-${p.job_id}`, dataset: { job: p.job_id } }, `job ${p.job_id}`);
}

function statusCell(p, fitted, version) {
  if (p.retracted) {
    return h("span", { class: "badge retracted", title: p.retracted_reason ?? "" },
      "retracted", p.retracted_reason ? `: ${p.retracted_reason}` : "");
  }
  return fitted.has(p.id) ? `in v${version}` : "not fitted";
}

export function render(state) {
  const fitted = new Set(state.model?.primitive_ids ?? []);
  const sorted = [...state.primitives].sort((a, b) => taskOf(state, a) - taskOf(state, b) || a.id - b.id);
  $("#task-note").textContent = `${state.primitives.filter((p) => !p.retracted).length} stored, `
    + `${state.primitives.filter((p) => p.retracted).length} retracted; shaded: the skill's nominal `
    + "range (green) and the current model's task bounds (blue); no reward: drawn at 0";
  fill($("#primitives tbody"), sorted.map((p) => h("tr", {
    class: p.retracted ? "retracted" : null, dataset: { id: p.id },
  },
  h("td", {}, p.id), h("td", {}, num(taskOf(state, p))), h("td", {}, p.source),
  h("td", {}, num(p.reward)), h("td", {}, p.rollouts ?? "-"), h("td", {}, jobCell(p)),
  h("td", {}, statusCell(p, fitted, state.version)))));

  const xs = sorted.map((p) => taskOf(state, p));
  const reward = (keep) => sorted.map((p) => (keep(p) ? p.reward ?? 0 : null));
  const points = (color) => ({ show: true, size: 9, fill: color, stroke: color });
  plot("task", $("#plot-task"), {
    key: "task",
    height: 200,
    legend: false,  // the table below says what each point is
    series: [
      { label: `${state.param.name} (${state.param.unit})`, value: (u, v) => num(v) },
      { label: "reward", stroke: METHOD_COLORS.model, paths: () => null, points: points(METHOD_COLORS.model) },
      { label: "retracted", stroke: GREY, paths: () => null, points: points(GREY) },
    ],
    axes: [{ label: `${state.param.name} (${state.param.unit})` }, { label: "reward" }],
    scales: { x: { range: state.axis }, y: { range: [0, 1.05] } },
    ranges: taskRanges(state),
    markers: state.length === undefined ? [] : [{ x: state.length, color: MARKER }],
  }, [xs, reward((p) => !p.retracted), reward((p) => p.retracted)]);
}

export function markLength(length) {
  redraw("task", { markers: [{ x: length, color: MARKER }] });
}
