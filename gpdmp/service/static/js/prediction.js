// The prediction panel: a slider and a number box per task component; per DMP dimension d(t),
// and the path of the first two dimensions, as predicted by each chosen method
// (GET /predict?include=trajectory at the displayed model version), the stored primitives' own
// trajectories faint behind. The task's components and the dimensions come from the skill,
// the methods from the OpenAPI document.
import { api } from "./api.js";
import { $, debounce, fill, h, num, orders, setStatus } from "./dom.js";
import { drawOrder, style } from "./methods.js";
import { destroyOthers, FAINT, plot, xyPath } from "./plot.js";
import * as task from "./task.js";

const DEBOUNCE_MS = 150;
const MAX_STORED = 40;   // stored trajectories drawn behind (each one request, cached per version)

let latest = 0;          // sequence number of the newest update; older answers are dropped
let inFlight = null;     // AbortController of the predictions being fetched
const storedCache = new Map();  // "skill@version" -> Promise<[{task, trajectory}]>
let onTaskChange = () => {};
let schedule = () => {};

const range = (c) => $(`#${c.key}-range`);
const numberBox = (c) => $(`#${c.key}-number`);
const chosenMethods = (state) => {
  const chosen = new Set([...document.querySelectorAll("#methods input[name=method]:checked")].map((i) => i.value));
  return drawOrder(state.methods, state.defaultMethod).filter((m) => chosen.has(m));
};
// The plots' names: one per dimension and the path of the first two.
const timePlot = (dim) => `pred-${dim}`;
const pathPlot = (state) => (state.dims.length > 1 ? `pred-${state.dims[0]}${state.dims[1]}` : null);

export function init(state, onTask) {
  onTaskChange = onTask;
  schedule = debounce(() => update(state), DEBOUNCE_MS);
  $("#show-stored").addEventListener("change", () => update(state));
}

// The methods' checkboxes, once: every method of GET /predict, all checked.
export function methods(state) {
  $("#methods").replaceChildren(h("legend", {}, "Methods"), ...state.methods.map((m) => h("label", {},
    h("input", { type: "checkbox", name: "method", value: m, checked: true, onchange: () => update(state) }),
    ` ${style(m).label}`)));
}

function setValue(state, c, value) {
  state.task = task.withValue(state.task, c, value);
  onTaskChange(state.task);
  rangesNote(state);
}

function control(state, c) {
  const [lo, hi] = state.axes[c.key];
  const step = String(task.step(state.axes[c.key]));
  const label = task.withUnit(c);
  const attrs = { min: String(lo), max: String(hi), step, value: String(task.valueOf(state.task, c)) };
  const slider = h("input", { type: "range", id: `${c.key}-range`, "aria-labelledby": `${c.key}-label`, ...attrs });
  const box = h("input", { type: "number", id: `${c.key}-number`, "aria-label": `${label}, exact value`, ...attrs });
  slider.addEventListener("input", () => {
    box.value = slider.value;
    setValue(state, c, Number(slider.value));
    schedule();
  });
  box.addEventListener("change", () => {
    const value = Number(box.value);
    if (!Number.isFinite(value) || value < lo || value > hi) {
      box.setCustomValidity(`between ${lo} and ${hi}`);
      box.reportValidity();
      return;
    }
    box.setCustomValidity("");
    slider.value = String(value);
    setValue(state, c, value);
    schedule();
  });
  return h("div", { class: "task-control", dataset: { component: c.key } },
    h("label", { for: `${c.key}-range`, id: `${c.key}-label` }, label), slider, box,
    h("div", { class: "ruler", "aria-hidden": "true" },
      h("span", { class: "nominal-range" }), h("span", { class: "task-bounds" })));
}

// A new skill: its inputs and its plots.
export function configure(state) {
  $("#task-inputs").replaceChildren(...state.components.map((c) => control(state, c)));
  const names = [...state.dims.map(timePlot), pathPlot(state)].filter(Boolean);
  destroyOthers("pred-", names);
  $("#prediction-plots").replaceChildren(...names.map((name) => h("div", {
    class: name === pathPlot(state) ? "plot path" : "plot", id: `plot-${name}` })));
}

function rangesNote(state) {
  const notes = [];
  for (const c of state.components) {
    const axis = state.axes[c.key];
    const pct = (x) => (100 * (x - axis[0])) / (axis[1] - axis[0]);
    const fitted = task.bounds(state.model, c);
    const ruler = document.querySelector(`.task-control[data-component="${c.key}"] .ruler`);
    const mark = (node, r) => {
      node.hidden = !r;
      if (r) Object.assign(node.style, { left: `${pct(r[0])}%`, width: `${pct(r[1]) - pct(r[0])}%` });
    };
    mark(ruler.querySelector(".nominal-range"), c.nominal);
    mark(ruler.querySelector(".task-bounds"), fitted);
    const name = state.components.length > 1 ? `${c.label}: ` : "";
    notes.push(name + (fitted ? `task bounds ${num(fitted[0])}-${num(fitted[1])} ${c.unit} (v${state.version})` : "no model yet")
      + (c.nominal ? `; nominal range ${num(c.nominal[0])}-${num(c.nominal[1])} ${c.unit}` : ""));
  }
  $("#ranges-note").textContent = notes.join(" | ");
}

export function render(state) {
  rangesNote(state);
  update(state);
}

// The stored primitives' trajectories of a version: /predict with method=nearest at each one's
// own task answers that primitive's rollout (public API; no private endpoint for the page).
function storedTrajectories(state) {
  const key = `${state.skill.name}@${state.version}`;
  if (!storedCache.has(key)) {
    const fitted = new Set(state.model?.primitive_ids ?? []);
    const byKey = new Map(state.primitives.filter((p) => fitted.has(p.id)).map((p) => [JSON.stringify(p.task), p.task]));
    const first = state.components[0];
    const tasks = [...byKey.values()].sort((a, b) => task.valueOf(a, first) - task.valueOf(b, first));
    // Evenly thinned to MAX_STORED so a large database does not flood the service.
    const step = Math.max(1, tasks.length / MAX_STORED);
    const picked = [];
    for (let i = 0; i < tasks.length && picked.length < MAX_STORED; i += step) picked.push(tasks[Math.floor(i)]);
    storedCache.set(key, (async () => {
      const out = [];
      for (const t of picked) {  // one at a time: this is background work
        const pred = await api("/predict", { params: {
          skill: state.skill.name, method: "nearest", version: state.version, include: "trajectory",
          ...task.query(t),
        } });
        out.push({ task: t, trajectory: pred.trajectory });
      }
      return out;
    })().catch((error) => {
      storedCache.delete(key);  // try again on the next update
      throw error;
    }));
  }
  return storedCache.get(key);
}

async function predictAll(state, methods, at, signal) {
  return Promise.all(methods.map(async (method) => {
    try {
      return [method, await api("/predict", { signal, params: {
        skill: state.skill.name, method, version: state.version, include: "trajectory", ...task.query(at),
      } })];
    } catch (error) {
      if (error.name === "AbortError") throw error;
      return [method, { error: error.message }];
    }
  }));
}

export async function update(state) {
  const seq = ++latest;
  inFlight?.abort();
  if (!state.version || !state.model) {
    fill($("#prediction-summary tbody"), [h("tr", {}, h("td", { colspan: 7 }, "no model version yet: store a primitive"))]);
    return;
  }
  const controller = (inFlight = new AbortController());
  const at = state.task;
  const methods = chosenMethods(state);
  let results;
  let stored = [];
  try {
    [results, stored] = await Promise.all([
      predictAll(state, methods, at, controller.signal),
      $("#show-stored").checked ? storedTrajectories(state) : [],
    ]);
  } catch (error) {
    if (error.name !== "AbortError") setStatus(`prediction failed: ${error.message}`, "error");
    return;
  }
  if (seq !== latest) return;
  state.predictions = Object.fromEntries(results);
  summary(state, results);
  draw(state, results.filter(([, r]) => r.trajectory), stored);
}

function summary(state, results) {
  // The service's own flag: the task lies outside the primitives the version was fitted on.
  const flag = $("#extrapolation-flag");
  const answered = results.map(([, r]) => r).find((r) => !r.error);
  flag.hidden = !answered?.extrapolation;
  flag.textContent = answered?.extrapolation
    ? `${task.text(state, state.task, num)}: extrapolation (outside the task bounds)` : "";
  const listed = [...results].reverse();  // the default method first
  fill($("#prediction-summary tbody"), listed.map(([method, r]) => h("tr", { dataset: { method } },
    h("td", {}, h("span", { class: "chip", style: `background:${style(method).color}` }), style(method).label),
    ...(r.error ? [h("td", { colspan: 6, class: "error" }, r.error)] : [
      h("td", {}, `v${r.version}${r.alias ? ` (${r.alias})` : ""}`),
      h("td", {}, orders(r.orders)),
      h("td", { class: r.extrapolation ? "flag" : null }, r.extrapolation ? "yes" : "no"),
      h("td", {}, r.in_nominal_range ? "yes" : "no"),
      limitsCell(r),
      h("td", { class: "peaks" }, peaksText(r.peaks)),
    ]))));
}

// The safety gate's verdict (GET /predict's within_limits): what exceeds the robot's limits as
// the cell's tooltip and below the table.
function limitsCell(r) {
  if (r.within_limits === null || r.within_limits === undefined) return h("td", {}, "no limits");
  if (r.within_limits) return h("td", { class: "within-limits" }, "yes");
  return h("td", { class: "flag outside-limits", title: r.violations.join("\n") },
    `NO: ${r.violations[0]}${r.violations.length > 1 ? ` (+${r.violations.length - 1})` : ""}`);
}

// Per quantity the largest peak over the axes, e.g. "|v| 1.33 m/s (y), |a| 14.0 m/s² (z)".
function peaksText(peaks) {
  if (!peaks) return "-";
  const units = { velocity: ["|v|", "m/s"], acceleration: ["|a|", "m/s²"], jerk: ["|j|", "m/s³"] };
  return Object.entries(units).map(([name, [symbol, unit]]) => {
    const [axis, value] = Object.entries(peaks[name]).reduce((a, b) => (b[1] > a[1] ? b : a));
    return `${symbol} ${value.toPrecision(3)} ${unit} (${axis})`;
  }).join(", ");
}

function draw(state, results, stored) {
  const t = results[0]?.[1].trajectory.t ?? stored[0]?.trajectory.t ?? [];
  const behind = stored.filter((s) => s.trajectory.t.length === t.length);
  const key = `${behind.length}|${results.map(([m]) => m).join(",")}`;
  const faint = (s) => ({ label: `stored ${task.text(state, s.task, String)}`, stroke: FAINT, width: 1, points: { show: false } });
  const bold = ([method]) => {
    const s = style(method);
    return { label: method, stroke: s.color, width: s.width, dash: s.dash, points: { show: false } };
  };
  for (const dim of state.dims) {
    plot(timePlot(dim), $(`#plot-${timePlot(dim)}`), {
      key, title: `${dim}(t)`, legend: false, height: 230,
      series: [{ label: "t (s)" }, ...behind.map(faint), ...results.map(bold)],
      axes: [{ label: "t (s)" }, { label: dim, size: 60 }],
    }, [t, ...behind.map((s) => s.trajectory[dim]), ...results.map(([, r]) => r.trajectory[dim])]);
  }
  const path = pathPlot(state);
  if (!path) return;
  const [a, b] = state.dims;
  const facet = (s) => ({ ...s, facets: [{ scale: "x", auto: true }, { scale: "y", auto: true }], paths: xyPath });
  plot(path, $(`#plot-${path}`), {
    key, mode: 2, title: `${a}-${b} path`, height: 230,
    series: [{}, ...behind.map((s) => facet(faint(s))), ...results.map((r) => facet(bold(r)))],
    axes: [{ label: a }, { label: b, size: 60 }],
  }, [null, ...behind.map((s) => [s.trajectory[a], s.trajectory[b]]),
    ...results.map(([, r]) => [r.trajectory[a], r.trajectory[b]])]);
}
