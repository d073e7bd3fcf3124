// How the page draws each prediction method: the one presentation table, keyed by method name.
// Which methods exist is the API's business (the enum of GET /predict's `method` in the OpenAPI
// document, read by main.js); a method this table does not know is drawn in the default style.

const STYLES = {
  model: { label: "global model", color: "#1f63b4", width: 2.5 },
  // Baselines dashed, so the global model stays visible where they agree.
  lwr: { label: "LWR", color: "#d97000", dash: [7, 3] },
  gpr: { label: "GPR", color: "#23913a", dash: [2, 3] },
  nearest: { label: "nearest", color: "#b8323c", dash: [10, 3, 2, 3] },
};
// A method this table does not know yet.
const UNKNOWN = { color: "#6b4fa0", dash: [4, 2, 1, 2] };

export function style(method) {
  return { label: method, width: 1.75, ...(STYLES[method] ?? UNKNOWN) };
}

// The order to draw `methods` in: the default method (the global model) last, on top.
export function drawOrder(methods, preferred) {
  return [...methods].reverse().sort((a, b) => (a === preferred) - (b === preferred));
}

// Labels of the starting policies of a learning job (JobCreate.init's enum).
const INIT_LABELS = {
  auto: "auto (model, else demonstration)", model: "model prediction", nearest: "nearest primitive",
  demonstration: "demonstration",
};
export const initLabel = (init) => INIT_LABELS[init] ?? init;

// What the OpenAPI document says: the methods of GET /predict (and its default), the starting
// policies of a job.
export function fromOpenApi(openapi) {
  const method = openapi.paths["/predict"]?.get?.parameters?.find((p) => p.name === "method")?.schema;
  const init = openapi.components?.schemas?.JobCreate?.properties?.init;
  return {
    methods: method?.enum ?? ["model"],
    defaultMethod: method?.default ?? method?.enum?.[0] ?? "model",
    inits: init?.enum ?? [],
  };
}
