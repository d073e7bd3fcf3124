// Primitives along a task axis: a plot (reward over the chosen task component; retracted ones
// grey) with the model's task bounds and the skill's nominal range shaded, for a task of two or
// more components the task plane (the primitives as points, the prediction's task marked), and
// a table with a column per task component.
import { download } from "./api.js";
import { $, fill, h, num, setStatus } from "./dom.js";
import { ACCENT, GREY, plot, redraw, xyPoints } from "./plot.js";
import * as task from "./task.js";

export const NOMINAL_COLOR = "rgba(35, 145, 58, 0.10)";
export const BOUNDS_COLOR = "rgba(31, 99, 180, 0.14)";
const MARKER = "#333";

// The component the task-axis plots run along, and the two that span the task plane.
export const axisComponent = (state) => state.components[state.axis];
export const planeComponents = (state) => state.plane.map((i) => state.components[i]);

// Shaded ranges along component `c`: the nominal range and the model version's task bounds.
export function taskRanges(c, modelOut) {
  const ranges = [];
  if (c.nominal) ranges.push({ from: c.nominal[0], to: c.nominal[1], color: NOMINAL_COLOR });
  const fitted = task.bounds(modelOut, c);
  if (fitted) ranges.push({ from: fitted[0], to: fitted[1], color: BOUNDS_COLOR });
  return ranges;
}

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

// The axis and plane choosers, for a new skill (shown only for a task of several components).
export function configure(state, onChange) {
  const several = state.components.length > 1;
  $("#axis-controls").hidden = !several;
  $("#plot-task-plane").hidden = !several;
  const options = (selected) => state.components.map((c, i) => h("option", { value: i, selected: i === selected }, task.withUnit(c)));
  $("#task-axis").replaceChildren(...options(state.axis));
  $("#plane-x").replaceChildren(...options(state.plane[0]));
  $("#plane-y").replaceChildren(...options(state.plane[1]));
  $("#task-axis").onchange = () => {
    state.axis = Number($("#task-axis").value);
    onChange();
  };
  for (const [i, id] of [[0, "#plane-x"], [1, "#plane-y"]]) {
    $(id).onchange = () => {
      state.plane[i] = Number($(id).value);
      onChange();
    };
  }
  $("#primitives thead tr").replaceChildren(h("th", { scope: "col" }, "id"),
    ...state.components.map((c) => h("th", { scope: "col", class: "param-name" }, task.withUnit(c))),
    ...["source", "reward", "rollouts", "job", "status", "JSON"].map((name) => h("th", { scope: "col" }, name)));
}

export function render(state) {
  const fitted = new Set(state.model?.primitive_ids ?? []);
  const along = axisComponent(state);
  const at = (p, c = along) => task.valueOf(p.task, c);
  const sorted = [...state.primitives].sort((a, b) => at(a) - at(b) || a.id - b.id);
  $("#task-note").textContent = `${state.primitives.filter((p) => !p.retracted).length} stored, `
    + `${state.primitives.filter((p) => p.retracted).length} retracted; shaded: the skill's nominal `
    + "range (green) and the current model's task bounds (blue); no reward: drawn at 0";
  fill($("#primitives tbody"), sorted.map((p) => h("tr", {
    class: p.retracted ? "retracted" : null, dataset: { id: p.id },
  },
  h("td", {}, p.id), ...state.components.map((c) => h("td", {}, num(at(p, c)))), h("td", {}, p.source),
  h("td", {}, num(p.reward)), h("td", {}, p.rollouts ?? "-"), h("td", {}, jobCell(p)),
  h("td", {}, statusCell(p, fitted, state.version)),
  h("td", {}, h("button", { type: "button", class: "download", "aria-label": `download primitive ${p.id} as JSON`,
    onclick: () => download(`/primitives/${p.id}`, {}, `primitive-${p.id}.json`).catch((e) => setStatus(e.message, "error")) },
  "JSON")))));

  const reward = (keep) => sorted.map((p) => (keep(p) ? p.reward ?? 0 : null));
  const points = (color) => ({ show: true, size: 9, fill: color, stroke: color });
  const label = task.withUnit(along);
  plot("task", $("#plot-task"), {
    key: `task-${along.key}`,
    height: 200,
    legend: false,  // the table below says what each point is
    series: [
      { label, value: (u, v) => num(v) },
      { label: "reward", stroke: ACCENT, paths: () => null, points: points(ACCENT) },
      { label: "retracted", stroke: GREY, paths: () => null, points: points(GREY) },
    ],
    axes: [{ label }, { label: "reward" }],
    scales: { x: { range: state.axes[along.key] }, y: { range: [0, 1.05] } },
    ranges: taskRanges(along, state.model),
    markers: [{ x: task.valueOf(state.task, along), color: MARKER }],
  }, [sorted.map((p) => at(p)), reward((p) => !p.retracted), reward((p) => p.retracted)]);
  renderPlane(state);
}

// The task plane: every primitive as a point (retracted ones grey), the prediction's task as a
// ring.
function renderPlane(state) {
  if (state.components.length < 2) return;
  const [cx, cy] = planeComponents(state);
  const pairs = (keep) => {
    const kept = state.primitives.filter(keep);
    return [kept.map((p) => task.valueOf(p.task, cx)), kept.map((p) => task.valueOf(p.task, cy))];
  };
  const facets = [{ scale: "x", auto: false }, { scale: "y", auto: false }];
  plot("task-plane", $("#plot-task-plane"), {
    key: `plane-${cx.key}-${cy.key}`,
    mode: 2,
    title: `task plane: ${cx.label} x ${cy.label} (ring: the prediction's task)`,
    height: 240,
    series: [{},
      { label: "stored", stroke: ACCENT, fill: ACCENT, facets, paths: xyPoints, points: { size: 9 } },
      { label: "retracted", stroke: GREY, fill: GREY, facets, paths: xyPoints, points: { size: 7 } },
      { label: "prediction", stroke: "#333", fill: "rgba(0, 0, 0, 0)", facets, paths: xyPoints, points: { size: 14 } }],
    axes: [{ label: task.withUnit(cx) }, { label: task.withUnit(cy), size: 60 }],
    scales: { x: { range: state.axes[cx.key] }, y: { range: state.axes[cy.key] } },
  }, [null, pairs((p) => !p.retracted), pairs((p) => p.retracted), planeMark(state)]);
}

const planeMark = (state) => planeComponents(state).map((c) => [task.valueOf(state.task, c)]);

// The prediction's task moved: its marker on the task axis and in the task plane.
export function markTask(state) {
  redraw("task", { markers: [{ x: task.valueOf(state.task, axisComponent(state)), color: MARKER }] });
  if (state.components.length < 2) return;
  renderPlane(state);
}
