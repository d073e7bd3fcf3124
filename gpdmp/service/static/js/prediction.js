// The prediction panel: a slider and a number box for the task parameter; y(t), z(t) and the
// y-z path predicted by each chosen method (GET /predict?include=trajectory at the displayed
// model version), the stored primitives' own trajectories faint behind.
import { api } from "./api.js";
import { $, debounce, fill, h, num, orders, setStatus } from "./dom.js";
import { FAINT, METHOD_COLORS, plot, xyPath } from "./plot.js";
import { taskBounds } from "./primitives.js";

const DEBOUNCE_MS = 150;
const MAX_STORED = 40;   // stored trajectories drawn behind (each one request, cached per version)
const METHOD_LABELS = { model: "global model", lwr: "LWR", gpr: "GPR", nearest: "nearest" };
// Baselines dashed and drawn first, so the global model stays visible where they agree.
const METHOD_DASH = { model: undefined, lwr: [7, 3], gpr: [2, 3], nearest: [10, 3, 2, 3] };
const DRAW_ORDER = ["nearest", "gpr", "lwr", "model"];

let latest = 0;          // sequence number of the newest update; older answers are dropped
let inFlight = null;     // AbortController of the predictions being fetched
const storedCache = new Map();  // "skill@version" -> Promise<[{task, trajectory}]>
let onLengthChange = () => {};

const range = () => $("#length-range");
const numberBox = () => $("#length-number");
const chosenMethods = () => {
  const chosen = new Set([...document.querySelectorAll("#methods input[name=method]:checked")].map((i) => i.value));
  return DRAW_ORDER.filter((m) => chosen.has(m));
};

export function init(state, onLength) {
  onLengthChange = onLength;
  const schedule = debounce(() => update(state), DEBOUNCE_MS);
  range().addEventListener("input", () => {
    numberBox().value = range().value;
    setLength(state, Number(range().value));
    schedule();
  });
  numberBox().addEventListener("change", () => {
    const value = Number(numberBox().value);
    const [lo, hi] = state.axis;
    if (!Number.isFinite(value) || value < lo || value > hi) {
      numberBox().setCustomValidity(`between ${lo} and ${hi}`);
      numberBox().reportValidity();
      return;
    }
    numberBox().setCustomValidity("");
    range().value = String(value);
    setLength(state, value);
    schedule();
  });
  for (const box of document.querySelectorAll("#methods input, #show-stored")) {
    box.addEventListener("change", () => update(state));
  }
}

function setLength(state, value) {
  state.length = value;
  onLengthChange(value);
  rangesNote(state);
}

export function configure(state) {
  const [lo, hi] = state.axis;
  for (const input of [range(), numberBox()]) {
    input.min = String(lo);
    input.max = String(hi);
    input.step = "0.001";
  }
  const label = `${state.param.name} (${state.param.unit || "-"})`;
  $("#length-label").textContent = label;
  numberBox().setAttribute("aria-label", `${label}, exact value`);
  if (state.length === undefined || state.length < lo || state.length > hi) {
    const [nlo, nhi] = state.param.nominal ?? state.axis;
    state.length = Math.round(((nlo + nhi) / 2) * 1000) / 1000;
  }
  range().value = numberBox().value = String(state.length);
}

// Position as a percentage of the slider's axis.
const pct = (state, x) => (100 * (x - state.axis[0])) / (state.axis[1] - state.axis[0]);

function rangesNote(state) {
  const unit = state.param.unit;
  const fitted = taskBounds(state.model, state.param);
  const ruler = $("#ruler");
  const mark = (node, r) => {
    node.hidden = !r;
    if (r) Object.assign(node.style, { left: `${pct(state, r[0])}%`, width: `${pct(state, r[1]) - pct(state, r[0])}%` });
  };
  mark(ruler.querySelector(".nominal-range"), state.param.nominal);
  mark(ruler.querySelector(".task-bounds"), fitted);
  $("#ranges-note").textContent = (fitted
    ? `task bounds ${num(fitted[0])}-${num(fitted[1])} ${unit} (v${state.version})` : "no model yet")
    + (state.param.nominal ? `; nominal range ${num(state.param.nominal[0])}-${num(state.param.nominal[1])} ${unit}` : "");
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
    const tasks = [...new Set(state.primitives.filter((p) => fitted.has(p.id))
      .map((p) => p.task[state.param.name]))].sort((a, b) => a - b);
    // Evenly thinned to MAX_STORED so a large database does not flood the service.
    const step = Math.max(1, tasks.length / MAX_STORED);
    const picked = [];
    for (let i = 0; i < tasks.length && picked.length < MAX_STORED; i += step) picked.push(tasks[Math.floor(i)]);
    storedCache.set(key, (async () => {
      const out = [];
      for (const task of picked) {  // one at a time: this is background work
        const pred = await api("/predict", { params: {
          skill: state.skill.name, method: "nearest", version: state.version, include: "trajectory",
          [state.param.name]: task,
        } });
        out.push({ task, trajectory: pred.trajectory });
      }
      return out;
    })().catch((error) => {
      storedCache.delete(key);  // try again on the next update
      throw error;
    }));
  }
  return storedCache.get(key);
}

async function predictAll(state, methods, length, signal) {
  return Promise.all(methods.map(async (method) => {
    try {
      return [method, await api("/predict", { signal, params: {
        skill: state.skill.name, method, version: state.version, include: "trajectory",
        [state.param.name]: length,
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
    fill($("#prediction-summary tbody"), [h("tr", {}, h("td", { colspan: 5 }, "no model version yet: store a primitive"))]);
    return;
  }
  const controller = (inFlight = new AbortController());
  const length = state.length;
  const methods = chosenMethods();
  let results;
  let stored = [];
  try {
    [results, stored] = await Promise.all([
      predictAll(state, methods, length, controller.signal),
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
    ? `${num(state.length)} ${state.param.unit}: extrapolation (outside the task bounds)` : "";
  const listed = [...results].reverse();  // the global model first
  fill($("#prediction-summary tbody"), listed.map(([method, r]) => h("tr", { dataset: { method } },
    h("td", {}, h("span", { class: "chip", style: `background:${METHOD_COLORS[method]}` }), METHOD_LABELS[method]),
    ...(r.error ? [h("td", { colspan: 4, class: "error" }, r.error)] : [
      h("td", {}, `v${r.version}`),
      h("td", {}, orders(r.orders)),
      h("td", { class: r.extrapolation ? "flag" : null }, r.extrapolation ? "yes" : "no"),
      h("td", {}, r.in_nominal_range ? "yes" : "no"),
    ]))));
}

function draw(state, results, stored) {
  const t = results[0]?.[1].trajectory.t ?? stored[0]?.trajectory.t ?? [];
  const behind = stored.filter((s) => s.trajectory.t.length === t.length);
  const key = `${behind.length}|${results.map(([m]) => m).join(",")}`;
  const faint = (s) => ({ label: `stored ${s.task}`, stroke: FAINT, width: 1, points: { show: false } });
  const bold = ([method]) => ({
    label: method, stroke: METHOD_COLORS[method], width: method === "model" ? 2.5 : 1.75,
    dash: METHOD_DASH[method], points: { show: false },
  });
  for (const dim of ["y", "z"]) {
    plot(`pred-${dim}`, $(`#plot-pred-${dim}`), {
      key, title: `${dim}(t)`, legend: false, height: 230,
      series: [{ label: "t (s)" }, ...behind.map(faint), ...results.map(bold)],
      axes: [{ label: "t (s)" }, { label: `${dim} (m)`, size: 60 }],
    }, [t, ...behind.map((s) => s.trajectory[dim]), ...results.map(([, r]) => r.trajectory[dim])]);
  }
  const facet = (s) => ({ ...s, facets: [{ scale: "x", auto: true }, { scale: "y", auto: true }], paths: xyPath });
  plot("pred-yz", $("#plot-pred-yz"), {
    key, mode: 2, title: "y-z path", height: 230,
    series: [{}, ...behind.map((s) => facet(faint(s))), ...results.map((r) => facet(bold(r)))],
    axes: [{ label: "y (m)" }, { label: "z (m)", size: 60 }],
  }, [null, ...behind.map((s) => [s.trajectory.y, s.trajectory.z]),
    ...results.map(([, r]) => [r.trajectory.y, r.trajectory.z])]);
}
