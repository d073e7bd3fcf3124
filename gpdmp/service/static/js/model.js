// The model panel (orders per dimension and every criterion's cost per order) and the version
// history (orders and K over versions, what each insert or retraction changed).
import { download } from "./api.js";
import { $, fill, h, num, orders, setStatus, when } from "./dom.js";
import { destroyOthers, plot, spaced, uPlot } from "./plot.js";
import * as task from "./task.js";

const CRITERION_COLORS = ["#1f63b4", "#d97000", "#23913a", "#b8323c", "#7b4fb0", "#6b6b6b"];
const DIM_COLORS = ["#1f63b4", "#d97000", "#23913a", "#b8323c"];

// Asinh axis labels at 0 and whole decades only (its minor ticks would overlap), 1e+8 rather
// than 100,000,000, and of those only as many as fit without overlapping (`spaced`: a cost
// range of 22 decades has a tick per decade).
function compact(u, splits, axisIdx) {
  return spaced(u, splits, axisIdx, splits.map((v) => {
    if (v === null || v === undefined) return "";
    if (v === 0) return "0";
    const decade = Math.log10(Math.abs(v));
    if (Math.abs(decade - Math.round(decade)) > 1e-9) return "";
    return Math.abs(v) >= 1e4 ? v.toExponential(0) : String(v);
  }));
}

let open = () => {};

// `onOpen(version)`: show that model version in every panel (main.js).
export function init(onOpen) {
  open = onOpen;
}

export function render(state) {
  const m = state.model;
  renderHistory(state);
  const container = $("#criteria-plots");
  if (!m) {
    $("#model-summary").textContent = "No model version yet: store a primitive (POST /primitives).";
    container.replaceChildren();
    destroyOthers("criteria-", []);
    $("#criteria-table").replaceChildren();
    return;
  }
  const fitted = state.components.map((c) => [c, task.bounds(m, c)]).filter(([, b]) => b)
    .map(([c, b]) => `${state.components.length > 1 ? `${c.label} ` : ""}${num(b[0])}-${num(b[1])} ${c.unit}`.trim());
  $("#model-summary").replaceChildren(
    `Version ${m.version} (${m.cause} of primitive ${m.primitive_id}), fitted on K = ${m.n_primitives}`
    + ` primitives; orders chosen by ${m.criterion}: `,
    h("strong", { id: "model-orders" }, orders(m.orders)),
    fitted.length ? `; task bounds ${fitted.join(", ")}` : "",
  );
  const table = m.table ?? {};
  const criteria = Object.keys(table);
  const dims = Object.keys(m.orders ?? {});
  // One plot per dimension; each criterion's cost minus its own minimum (0 at the order it
  // would pick), on an asinh scale: the criteria differ by orders of magnitude.
  const divs = dims.map((dim) => $(`#plot-criteria-${dim}`) ?? h("div", { class: "plot", id: `plot-criteria-${dim}` }));
  container.replaceChildren(...divs);
  destroyOthers("criteria-", dims.map((dim) => `criteria-${dim}`));  // another skill's dimensions
  dims.forEach((dim, i) => {
    const ordersOf = [...new Set(criteria.flatMap((c) => Object.keys(table[c][dim] ?? {})))].map(Number).sort((a, b) => a - b);
    const relative = criteria.map((c) => {
      const values = ordersOf.map((p) => table[c][dim]?.[p] ?? null);
      const best = Math.min(...values.filter((v) => v !== null));
      return values.map((v) => (v === null ? null : v - best));
    });
    plot(`criteria-${dim}`, divs[i], {
      key: `${criteria.join(",")}|${ordersOf.join(",")}`,
      title: `${dim}: cost per order (minus each criterion's minimum); chosen ${m.orders[dim]}`,
      height: 220,
      series: [{ label: "order" }, ...criteria.map((c, j) => ({
        label: c, stroke: CRITERION_COLORS[j % CRITERION_COLORS.length], width: c === m.criterion ? 3 : 1.5,
        points: { show: true, size: c === m.criterion ? 8 : 5 }, value: (u, v) => num(v, 2),
      }))],
      axes: [{ label: "order", incrs: [1] }, { label: "cost - min", size: 60, values: compact }],
      scales: { y: { distr: 4, asinh: 1 } },
      markers: [{ x: m.orders[dim], color: "#222" }],
    }, [ordersOf, ...relative]);
  });
  criteriaTable(m, criteria, dims);
}

function criteriaTable(m, criteria, dims) {
  const table = m.table;
  const ordersOf = [...new Set(criteria.flatMap((c) => dims.flatMap((d) => Object.keys(table[c][d] ?? {}))))].sort();
  const head = h("tr", {}, h("th", { scope: "col" }, "criterion"), h("th", { scope: "col" }, "dim"),
    ...ordersOf.map((p) => h("th", { scope: "col" }, `order ${p}`)));
  const rows = criteria.flatMap((c) => dims.map((d) => {
    const values = ordersOf.map((p) => table[c][d]?.[p] ?? null);
    const finite = values.filter((v) => v !== null);
    const best = finite.length ? Math.min(...finite) : null;
    return h("tr", { class: c === m.criterion ? "chosen-criterion" : null },
      h("th", { scope: "row" }, c), h("td", {}, d),
      ...values.map((v) => h("td", { class: v !== null && v === best ? "lowest" : null }, num(v, 3))));
  }));
  $("#criteria-table").replaceChildren(h("thead", {}, head), h("tbody", {}, rows));
}

// The aliases (PUT /skills/{name}/aliases/{alias}) and which version the panels show.
function renderAliases(state) {
  $("#aliases-note").textContent = state.aliases.length
    ? `Aliases: ${state.aliases.map((a) => `${a.alias} → v${a.version}${a.retracted.length ? " (fitted on a since retracted primitive)" : ""}`).join(", ")}`
    : "No aliases (PUT /skills/{name}/aliases/{alias} pins a version).";
  const note = $("#pinned-note");
  note.hidden = state.pinned === null;
  note.replaceChildren(...(state.pinned === null ? [] : [
    `Showing version ${state.pinned}, not the current ${state.current}: the model, predictions and primitives are that version's. `,
    h("button", { type: "button", id: "back-to-current", onclick: () => open(state.current) }, "back to the current version")]));
}

function renderHistory(state) {
  const items = state.history;
  const dims = [...new Set(items.flatMap((v) => Object.keys(v.orders ?? {})))];
  renderAliases(state);
  const pinnedBy = (version) => state.aliases.filter((a) => a.version === version).map((a) => a.alias).join(", ");
  const skill = state.skill.name;
  fill($("#history tbody"), [...items].reverse().map((v) => h("tr", {
    dataset: { version: v.version }, class: v.version === state.version ? "shown-version" : null },
  h("td", {}, `v${v.version}`),
  h("td", {}, v.cause === "insert" ? `+ primitive ${v.primitive_id}` : `- primitive ${v.primitive_id} (retracted)`),
  h("td", {}, v.n_primitives), h("td", {}, orders(v.orders)), h("td", { class: "aliases" }, pinnedBy(v.version)),
  h("td", {}, when(v.created_at)),
  h("td", { class: "actions" },
    h("button", { type: "button", class: "open-version", disabled: v.version === state.version,
      "aria-label": `open version ${v.version}`, onclick: () => open(v.version) }, "open"),
    h("button", { type: "button", class: "download", "aria-label": `download version ${v.version} as JSON`,
      onclick: () => download("/model", { skill, version: v.version }, `${skill}-v${v.version}.json`)
        .catch((e) => setStatus(e.message, "error")) }, "JSON")))));
  plot("history", $("#plot-history"), {
    key: dims.join(","),
    height: 200,
    series: [{ label: "version" },
      ...dims.map((d, i) => ({ label: `order ${d}`, stroke: DIM_COLORS[i % DIM_COLORS.length], width: 2,
        paths: uPlot.paths.stepped({ align: 1 }) })),
      { label: "K", stroke: "#999", width: 1, dash: [4, 4], scale: "k" }],
    axes: [{ label: "model version", incrs: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000] },
      { label: "order", incrs: [1] },
      { label: "K primitives", side: 1, scale: "k", grid: { show: false } }],
  }, [items.map((v) => v.version), ...dims.map((d) => items.map((v) => v.orders?.[d] ?? null)),
    items.map((v) => v.n_primitives)]);
}
