// A skill's task as the page uses it, read from GET /skills/{name}: its components (one per
// scalar task parameter, one per entry of a vector parameter), their values in a task dict,
// their ranges, and the query a task makes for GET /predict. Nothing here knows a skill.

// Components of the skill's task vector, in the skill's order: {key, name, index, label, unit,
// nominal, limits}; `key` is unique and safe in an element id (parameter names are
// [a-z][a-z0-9_]*), `index` the entry of a vector parameter (null for a scalar one).
export function components(skill) {
  return skill.parameters.flatMap((p) => {
    const size = p.size ?? 1;
    return Array.from({ length: size }, (_, i) => ({
      key: size === 1 ? p.name : `${p.name}-${i}`,
      name: p.name,
      index: size === 1 ? null : i,
      label: size === 1 ? p.name : `${p.name}[${i}]`,
      unit: p.unit ?? "",
      nominal: p.nominal ?? null,
      limits: p.limits ?? null,
    }));
  });
}

export const withUnit = (c) => `${c.label} (${c.unit || "-"})`;

// The component's value in a task dict ({length: 0.37} or {target: [0.1, 0.2], speed: 0.5}).
export function valueOf(task, c) {
  const value = task?.[c.name];
  return c.index === null ? value : value?.[c.index];
}

// A copy of `task` with the component set to `value`.
export function withValue(task, c, value) {
  if (c.index === null) return { ...task, [c.name]: value };
  const vector = [...(task[c.name] ?? [])];
  vector[c.index] = value;
  return { ...task, [c.name]: vector };
}

// GET /predict's query for a task: one parameter per task parameter, a vector comma-joined.
export function query(task) {
  return Object.fromEntries(Object.entries(task).map(([name, v]) => [name, Array.isArray(v) ? v.join(",") : v]));
}

// The task as short text, e.g. "0.370" or "1.200, 0.300".
export const text = (state, task, format) => state.components.map((c) => format(valueOf(task, c))).join(", ");

// A model version's task bounds for the component ([lo, hi]) or null.
export function bounds(modelOut, c) {
  const b = modelOut?.task_bounds?.[c.name];
  const pair = c.index === null ? b : b?.[c.index];
  return Array.isArray(pair) && typeof pair[0] === "number" ? pair : null;
}

// The range a component's input and plot axis span: its limits, else its nominal range, else
// around the primitives fitted so far, else [0, 1].
export function axis(c, modelOut) {
  if (c.limits) return [...c.limits];
  if (c.nominal) return [...c.nominal];
  const b = bounds(modelOut, c);
  if (!b) return [0, 1];
  const span = b[1] - b[0] || Math.max(Math.abs(b[0]), 1);
  return [b[0] - span / 2, b[1] + span / 2];
}

// A round slider step: about a hundredth of the axis (1 mm for ball-in-cup's 0.2-0.6 m).
export const step = ([lo, hi]) => 10 ** Math.floor(Math.log10((hi - lo) / 100));

export function rounded(x, stepSize) {
  const digits = Math.max(0, -Math.floor(Math.log10(stepSize)));
  return Number((Math.round(x / stepSize) * stepSize).toFixed(digits));
}

// The starting task: each component in the middle of its nominal range (else of its axis).
export function middle(state) {
  let task = {};
  for (const c of state.components) {
    const [lo, hi] = c.nominal ?? state.axes[c.key];
    task = withValue(task, c, rounded((lo + hi) / 2, step(state.axes[c.key])));
  }
  return task;
}
