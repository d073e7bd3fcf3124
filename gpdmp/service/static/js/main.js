// The dashboard: loads a skill through the public JSON API and renders every panel; polls the
// skill's current model version so inserts and retractions (e.g. by jobs) show up by themselves.
// What a skill is (its task components, its DMP dimensions) comes from GET /skills/{name}; which
// prediction methods and job options exist from the OpenAPI document. `?skill=NAME` opens that
// skill.
import * as access from "./access.js";
import { api, apiAll } from "./api.js";
import * as campaigns from "./campaigns.js";
import { $, h, setStatus } from "./dom.js";
import * as jobs from "./jobs.js";
import { fromOpenApi } from "./methods.js";
import * as model from "./model.js";
import { plotData } from "./plot.js";
import * as prediction from "./prediction.js";
import * as primitives from "./primitives.js";
import * as task from "./task.js";
import * as validity from "./validity.js";

const POLL_MS = 3000;

// Everything the panels show, as the API returned it. `components` are the skill's task
// components (js/task.js), `axes` their ranges by key, `task` the prediction panel's task (a
// task dict, as the API takes it), `axis` the component the task-axis plots run along and
// `plane` the two that span the task plane (indices into `components`). `version` is the model
// version every panel shows: the current one (`current`), or an older one opened from the
// version history (`pinned`); `aliases` the skill's aliases (GET /skills/{name}/aliases).
const state = {
  skill: null, components: [], dims: [], axes: {}, task: {}, axis: 0, plane: [0, 1],
  version: 0, current: 0, pinned: null, aliases: [], model: null, primitives: [], history: [],
  methods: [], defaultMethod: "model", inits: [],
};
window.gpdmp = { state, plotData };

async function fetchAll() {
  const { skill } = state;
  const [items, history, aliases] = await Promise.all([
    apiAll("/primitives", { skill: skill.name, include_retracted: true }),
    apiAll("/model/history", { skill: skill.name }),
    api(`/skills/${encodeURIComponent(skill.name)}/aliases`).catch(() => []),
  ]);
  const current = history.length ? history[history.length - 1].version : 0;
  const version = state.pinned ?? current;
  state.model = version ? await api("/model", { params: { skill: skill.name, version } }) : null;
  state.version = version;
  state.current = current;
  state.aliases = aliases;
  state.primitives = items;
  state.history = history;
}

function renderAll() {
  primitives.render(state);
  model.render(state);
  prediction.render(state);
}

async function refresh() {
  await fetchAll();
  renderAll();
  await validity.load(state);
  setStatus(state.version ? `model version ${state.version}` : "no primitives yet", "ok");
}

async function loadSkill(name) {
  const skill = await api(`/skills/${encodeURIComponent(name)}`);
  state.skill = skill;
  state.pinned = null;
  state.components = task.components(skill);
  state.dims = skill.dmp.dims;
  state.axis = 0;
  state.plane = [0, Math.min(1, state.components.length - 1)];
  await fetchAll();
  // Ranges from the skill's limits (else its nominal range, else the fitted primitives).
  state.axes = Object.fromEntries(state.components.map((c) => [c.key, task.axis(c, state.model)]));
  state.task = task.middle(state);
  prediction.configure(state);
  primitives.configure(state, () => {
    primitives.render(state);
    validity.show(state);
  });
  validity.configure(state);
  jobs.configure(state);
  campaigns.configure(state);
  renderAll();
  await validity.load(state);
  setStatus(state.version ? `model version ${state.version}` : "no primitives yet", "ok");
  document.body.dataset.skill = skill.name;  // tests wait for this
}

// Open an older model version in every panel (null: back to the current one).
async function openVersion(version) {
  state.pinned = version === state.current ? null : version;
  await refresh();
}

async function poll() {
  try {
    const skill = await api(`/skills/${encodeURIComponent(state.skill.name)}`);
    if (skill.current_version !== state.current) await refresh();
  } catch (error) {
    setStatus(`service unreachable: ${error.message}`, "error");
  } finally {
    setTimeout(poll, POLL_MS);
  }
}

async function start() {
  const [skills, openapi, me] = await Promise.all([api("/skills"), api("/openapi.json"),
    access.whoami()]);
  Object.assign(state, fromOpenApi(openapi));
  const permit = (identity) => {
    access.show(identity);
    jobs.permit({
      submit: access.allows(openapi, identity, "post", "/jobs"),
      cancel: access.allows(openapi, identity, "post", "/jobs/{job_id}/cancel"),
    }, identity);
  };
  document.addEventListener("gpdmp-token", () => access.whoami().then(permit).catch(fail));
  model.init((version) => openVersion(version).catch(fail));
  prediction.init(state, () => primitives.markTask(state));
  prediction.methods(state);
  validity.init(state);
  // The jobs panel appears only where the service has the job queue (its OpenAPI says so).
  await jobs.init(state, "/jobs" in openapi.paths);
  permit(me);
  campaigns.init(state, "/campaigns" in openapi.paths);
  const select = $("#skill");
  select.replaceChildren(...skills.map((s) => h("option", { value: s.name }, s.name)));
  select.addEventListener("change", () => loadSkill(select.value).catch(fail));
  if (!skills.length) {
    setStatus("the service has no skills", "error");
    return;
  }
  const asked = new URLSearchParams(window.location.search).get("skill");
  const preferred = skills.find((s) => s.name === asked) ?? skills.find((s) => s.name === "ball-in-cup")
    ?? skills[0];
  select.value = preferred.name;
  await loadSkill(preferred.name);
  document.body.dataset.ready = "true";  // tests wait for this
  setTimeout(poll, POLL_MS);
}

function fail(error) {
  setStatus(error.message, "error");
}

start().catch(fail);
