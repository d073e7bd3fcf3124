// Learning jobs (the service's job queue): submit, follow live progress (rollouts, best return,
// learning curve), cancel. Shown only where the service's OpenAPI lists /jobs. A job has ended
// when the service has set its `finished_at` (done, failed, dead or cancelled: nothing changes
// it any more); the form's task boxes come from the skill, its options from the OpenAPI document.
import { api, apiAll, ApiError } from "./api.js";
import { $, fill, h, num } from "./dom.js";
import { initLabel, style } from "./methods.js";
import { plot } from "./plot.js";
import * as task from "./task.js";

const ACTIVE_MS = 1000;  // poll while a job is queued or running
const IDLE_MS = 5000;
const SHOWN = 30;        // newest jobs in the table
const ended = (job) => job.finished_at !== null && job.finished_at !== undefined;

let enabled = false;
let selected = null;     // job id whose learning curve is plotted
let jobs = [];
let timer = null;
let stateRef = null;
let allowed = { submit: true, cancel: true };  // what the tab's token may do (permit)

export async function init(state, available) {
  enabled = available;
  stateRef = state;
  $("#jobs-panel").hidden = !available;
  if (!available) return;
  $("#job-init").replaceChildren(...state.inits.map((i) => h("option", { value: i }, initLabel(i))));
  $("#job-method").replaceChildren(...state.methods.map((m) => h("option", { value: m }, style(m).label)));
  $("#job-form").addEventListener("submit", (event) => {
    event.preventDefault();
    submit(state);
  });
  // A primitive's job link selects that job here.
  document.addEventListener("click", (event) => {
    const link = event.target.closest("a[data-job]");
    if (link) select(Number(link.dataset.job));
  });
}

// What the tab's token may do (js/access.js): without `submit` the form is disabled and says
// why; without `cancel` no cancel buttons.
export function permit(what, me) {
  allowed = what;
  if (!enabled) return;
  const form = $("#job-form");
  for (const control of form.elements) control.disabled = !what.submit;
  $("#job-form-status").textContent = what.submit ? ""
    : `token ${me.name} (scope ${me.scope}) cannot queue jobs: that needs scope write`;
  render();
}

// A new skill: one number box per task component, starting at the prediction's task.
export function configure(state) {
  if (!enabled) return;
  $("#job-task").replaceChildren(...state.components.map((c) => {
    const [lo, hi] = state.axes[c.key];
    return h("label", {}, `${task.withUnit(c)} `, h("input", {
      type: "number", id: `job-${c.key}`, name: `task-${c.key}`, required: true, min: String(lo),
      max: String(hi), step: String(task.step(state.axes[c.key])), value: String(task.valueOf(state.task, c)),
    }));
  }));
  schedule(0);
}

function schedule(ms) {
  clearTimeout(timer);
  timer = setTimeout(poll, ms);
}

async function poll() {
  try {
    // 100 a page: the queue's page limit need not be the primitives' 500.
    jobs = await apiAll("/jobs", { skill: stateRef.skill.name }, { limit: 100 });
    render();
  } catch (error) {
    $("#job-form-status").textContent = `jobs: ${error.message}`;
  }
  schedule(jobs.some((j) => !ended(j)) ? ACTIVE_MS : IDLE_MS);
}

function details(error) {
  if (!(error instanceof ApiError) || !Array.isArray(error.detail)) return error.message;
  return error.detail.map((d) => `${(d.loc ?? []).slice(1).join(".")}: ${d.msg}`).join("; ");
}

async function submit(state) {
  const form = $("#job-form");
  const status = $("#job-form-status");
  // By name through namedItem: form.elements.length is the number of controls.
  const value = (name) => form.elements.namedItem(name).value;
  let jobTask = {};
  for (const c of state.components) jobTask = task.withValue(jobTask, c, Number(value(`task-${c.key}`)));
  const body = { skill: state.skill.name, task: jobTask, init: value("init"), method: value("method") };
  for (const name of ["seed", "max_rollouts"]) if (value(name) !== "") body[name] = Number(value(name));
  status.textContent = "queueing...";  // so the answer below is told from an earlier one
  try {
    const job = await api("/jobs", { method: "POST", body });
    status.textContent = `queued job ${job.id}`;
    selected = job.id;
    schedule(0);
  } catch (error) {
    status.textContent = `refused: ${details(error)}`;
  }
}

async function cancel(id) {
  try {
    await api(`/jobs/${id}/cancel`, { method: "POST" });
  } catch (error) {
    $("#job-form-status").textContent = `cancel refused: ${details(error)}`;
  }
  schedule(0);
}

function select(id) {
  selected = id;
  render();
}

function resultCell(job) {
  if (job.primitive_id !== null && job.primitive_id !== undefined) {
    return `primitive ${job.primitive_id}` + (job.version ? ` -> v${job.version}` : "");
  }
  return job.error ? h("span", { class: "error", title: job.error }, job.error.slice(0, 60)) : "-";
}

function render() {
  if (!stateRef?.skill) return;  // permit() before the first skill is loaded
  const shown = [...jobs].reverse().slice(0, SHOWN);
  fill($("#jobs tbody"), shown.map((job) => h("tr", {
    id: `job-${job.id}`, class: job.id === selected ? "selected" : null,
    dataset: { jobId: job.id, status: job.status },
  },
  h("td", {}, job.id),
  h("td", {}, task.text(stateRef, job.task ?? {}, num)),
  h("td", {}, `${job.init}${job.init === "demonstration" ? "" : ` (${job.method})`}`
    + (job.alias ? ` alias ${job.alias}` : "") + (job.start_version ? ` v${job.start_version}` : "")),
  h("td", { class: `status status-${job.status}` }, job.status),
  // Rollouts against the job's cap (exploration rollouts; the stop test's come on top).
  h("td", { class: "rollouts", title: `${job.progress?.check_rollouts ?? 0} stop-test rollouts besides` },
    h("span", { class: "count" }, job.progress?.rollouts ?? 0), ` / ${job.max_rollouts}`),
  h("td", { class: "best" }, num(job.progress?.best)),
  h("td", {}, `${job.attempts}/${job.max_attempts}`),
  h("td", { class: "result" }, resultCell(job)),
  h("td", { class: "actions" },
    h("button", { type: "button", onclick: () => select(job.id), "aria-label": `learning curve of job ${job.id}` }, "curve"),
    ended(job) || !allowed.cancel ? null
      : h("button", { type: "button", class: "cancel", onclick: () => cancel(job.id), "aria-label": `cancel job ${job.id}` }, "cancel")))));
  // The job chosen on the page, else the newest that has a learning curve to show.
  const job = jobs.find((j) => j.id === selected)
    ?? shown.find((j) => j.progress?.curve?.length) ?? shown[0];
  const curve = job?.progress?.curve ?? [];
  plot("job-curve", $("#plot-job-curve"), {
    key: `curve-${job?.id}-${job?.status}`,  // the title names the job and its status
    title: job ? `job ${job.id}: learning curve (${job.status})` : "learning curve",
    height: 200,
    series: [{ label: "rollout" },
      { label: "return", stroke: "#d97000", width: 1, points: { show: false } },
      { label: "best", stroke: "#1f63b4", width: 2, points: { show: false } }],
    axes: [{ label: "rollout" }, { label: "return" }],
    scales: { y: { range: [0, 1] } },
  }, [curve.map((c) => c.rollout), curve.map((c) => c.return), curve.map((c) => c.best)]);
}
