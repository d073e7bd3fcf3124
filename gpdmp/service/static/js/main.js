// The dashboard: loads a skill through the public JSON API and renders every panel; polls the
// skill's current model version so inserts and retractions (e.g. by jobs) show up by themselves.
import { api, apiAll } from "./api.js";
import { $, h, setStatus } from "./dom.js";
import * as jobs from "./jobs.js";
import * as model from "./model.js";
import { plotData } from "./plot.js";
import * as prediction from "./prediction.js";
import * as primitives from "./primitives.js";
import * as validity from "./validity.js";

const POLL_MS = 3000;

// Everything the panels show, as the API returned it. `param` is the skill's (first scalar)
// task parameter, e.g. {name: "length", unit: "m", nominal: [0.3, 0.45], limits: [0.2, 0.6]}.
// `length` is the task parameter's value the prediction panel shows; `axis` its slider range.
const state = {
  skill: null, param: null, version: 0, model: null, primitives: [], history: [], axis: [0, 1],
  length: undefined,
};
window.gpdmp = { state, plotData };

function taskAxis(param) {
  const [lo, hi] = param.limits ?? param.nominal ?? [0, 1];
  return [lo, hi];
}

async function refresh() {
  const { skill } = state;
  const [items, history] = await Promise.all([
    apiAll("/primitives", { skill: skill.name, include_retracted: true }),
    apiAll("/model/history", { skill: skill.name }),
  ]);
  const version = history.length ? history[history.length - 1].version : 0;
  state.model = version ? await api("/model", { params: { skill: skill.name, version } }) : null;
  state.version = version;
  state.primitives = items;
  state.history = history;
  primitives.render(state);
  model.render(state);
  prediction.render(state);
  await validity.load(state);
  setStatus(version ? `model version ${version}` : "no primitives yet", "ok");
}

async function loadSkill(name) {
  const skill = await api(`/skills/${encodeURIComponent(name)}`);
  state.skill = skill;
  state.param = skill.parameters.find((p) => (p.size ?? 1) === 1) ?? null;
  if (!state.param) {
    setStatus(`skill ${name}: the dashboard needs a scalar task parameter`, "error");
    return;
  }
  state.axis = taskAxis(state.param);
  for (const node of document.querySelectorAll(".param-name")) node.textContent =
    `${state.param.name} (${state.param.unit || "-"})`;
  prediction.configure(state);
  jobs.configure(state);
  await refresh();
}

async function poll() {
  try {
    const skill = await api(`/skills/${encodeURIComponent(state.skill.name)}`);
    if (skill.current_version !== state.version) await refresh();
  } catch (error) {
    setStatus(`service unreachable: ${error.message}`, "error");
  } finally {
    setTimeout(poll, POLL_MS);
  }
}

async function start() {
  prediction.init(state, primitives.markLength);
  validity.init(state);
  const [skills, openapi] = await Promise.all([api("/skills"), api("/openapi.json")]);
  // The jobs panel appears only where the service has the job queue (its OpenAPI says so).
  await jobs.init(state, "/jobs" in openapi.paths);
  const select = $("#skill");
  select.replaceChildren(...skills.map((s) => h("option", { value: s.name }, s.name)));
  select.addEventListener("change", () => loadSkill(select.value).catch(fail));
  if (!skills.length) {
    setStatus("the service has no skills", "error");
    return;
  }
  const preferred = skills.find((s) => s.name === "ball-in-cup") ?? skills[0];
  select.value = preferred.name;
  await loadSkill(preferred.name);
  document.body.dataset.ready = "true";  // tests wait for this
  setTimeout(poll, POLL_MS);
}

function fail(error) {
  setStatus(error.message, "error");
}

start().catch(fail);
