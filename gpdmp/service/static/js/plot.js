// uPlot wrappers: one named plot per element, sized to its container, with shaded task ranges
// and vertical markers; named plots are readable as window.gpdmp.plots (console, browser tests).
import uPlot from "../vendor/uplot/uPlot.esm.js";

export { uPlot };
export const ACCENT = "#1f63b4";
export const FAINT = "rgba(70, 70, 70, 0.2)";
export const GREY = "#9a9a9a";

const plots = {};

// What the plot shows, for tests and the console: series labels, the data arrays, the heat
// map's cells and, per axis, the labelled ticks as [value, label, position in CSS px] (from
// uPlot's last drawn splits and values).
export function plotData(name) {
  const p = plots[name];
  if (!p) return null;
  const ticks = p.u.axes.map((a) => (a._splits ?? []).map((v, i) => [v, a._values?.[i] ?? "", p.u.valToPos(v, a.scale)])
    .filter(([, label]) => label !== "" && label !== null));
  return { labels: p.u.series.map((s) => s.label ?? null), data: p.u.data, cells: p.cells, ticks };
}

// A colour for a value in [0, 1] on a red-yellow-green scale (a heat map's), translucent.
export function heat(value) {
  const stops = [[0, [192, 57, 43]], [0.5, [241, 196, 15]], [1, [35, 145, 58]]];
  const v = Math.min(1, Math.max(0, value));
  const i = v <= 0.5 ? 0 : 1;
  const [a, ca] = stops[i];
  const [b, cb] = stops[i + 1];
  const f = (v - a) / (b - a);
  const [r, g, bl] = ca.map((c, k) => Math.round(c + f * (cb[k] - c)));
  return `rgba(${r}, ${g}, ${bl}, 0.55)`;
}

// Heat-map cells (mode 2 plots): rectangles {x, y, w, h, value} in data units, centred on
// (x, y), filled with heat(value) under the series.
function drawCells(u, p) {
  const { ctx, bbox } = u;
  ctx.save();
  ctx.beginPath();
  ctx.rect(bbox.left, bbox.top, bbox.width, bbox.height);
  ctx.clip();
  for (const { x, y, w, h, value } of p.cells) {
    const x0 = u.valToPos(x - w / 2, "x", true);
    const x1 = u.valToPos(x + w / 2, "x", true);
    const y0 = u.valToPos(y + h / 2, "y", true);
    const y1 = u.valToPos(y - h / 2, "y", true);
    ctx.fillStyle = heat(value);
    ctx.fillRect(x0, y0, x1 - x0, y1 - y0);
  }
  ctx.restore();
}

function drawRanges(u, p) {
  const { ctx, bbox } = u;
  for (const { from, to, color } of p.ranges) {
    const x0 = Math.max(bbox.left, u.valToPos(from, "x", true));
    const x1 = Math.min(bbox.left + bbox.width, u.valToPos(to, "x", true));
    if (!(x1 > x0)) continue;
    ctx.fillStyle = color;
    ctx.fillRect(x0, bbox.top, x1 - x0, bbox.height);
  }
}

function drawMarkers(u, p) {
  const { ctx, bbox } = u;
  for (const { x, color } of p.markers) {
    const px = u.valToPos(x, "x", true);
    if (px < bbox.left || px > bbox.left + bbox.width) continue;
    ctx.save();
    ctx.strokeStyle = color;
    ctx.lineWidth = 2 * uPlot.pxRatio;
    ctx.setLineDash([6 * uPlot.pxRatio, 4 * uPlot.pxRatio]);
    ctx.beginPath();
    ctx.moveTo(px, bbox.top);
    ctx.lineTo(px, bbox.top + bbox.height);
    ctx.stroke();
    ctx.restore();
  }
}

// Path through the points in their order (mode 2): a y-z path is not a function of y, and
// uPlot's own linear path decimates as if x were sorted.
export function xyPath(u, seriesIdx) {
  const [xs, ys] = u.data[seriesIdx];
  const { facets } = u.series[seriesIdx];
  const stroke = new Path2D();
  for (let i = 0; i < xs.length; i++) {
    const x = u.valToPos(xs[i], facets[0].scale, true);
    const y = u.valToPos(ys[i], facets[1].scale, true);
    if (i === 0) stroke.moveTo(x, y);
    else stroke.lineTo(x, y);
  }
  return { stroke, fill: null, clip: null, band: null, gaps: null, flags: 0 };
}

// Dots at (x, y) pairs (mode 2), e.g. (task, model version) where a version was tested.
export function xyPoints(u, seriesIdx) {
  const [xs, ys] = u.data[seriesIdx];
  const { facets, points } = u.series[seriesIdx];
  const radius = ((points?.size ?? 8) / 2) * uPlot.pxRatio;
  const dots = new Path2D();
  for (let i = 0; i < xs.length; i++) {
    const x = u.valToPos(xs[i], facets[0].scale, true);
    const y = u.valToPos(ys[i], facets[1].scale, true);
    dots.moveTo(x + radius, y);
    dots.arc(x, y, radius, 0, 2 * Math.PI);
  }
  return { stroke: dots, fill: dots, clip: null, band: null, gaps: null, flags: 0 };
}

// Axis labels no closer than `gap` CSS px: of `labels` (one per split, "" for none) keep the
// ones nearest 0 first, then every other label that is at least `gap` from each kept one.
// Dense ticks (an asinh scale's decades, many model versions) would print over each other.
export function spaced(u, splits, axisIdx, labels, gap = 14) {
  const scale = u.axes[axisIdx].scale;
  const kept = [];
  const order = splits.map((v, i) => i).filter((i) => labels[i])
    .sort((a, b) => Math.abs(splits[a]) - Math.abs(splits[b]));
  for (const i of order) {
    const pos = u.valToPos(splits[i], scale);
    if (kept.every((k) => Math.abs(k - pos) >= gap)) kept.push(pos);
    else labels[i] = "";
  }
  return labels;
}

export const bars = () => uPlot.paths.bars({ size: [0.7, 60] });

// Create or update the plot `name` in `el`. `key` names the series layout: the same key only
// swaps the data (cheap, as on every slider move); a new key rebuilds the plot.
export function plot(name, el, spec, data) {
  let p = plots[name];
  const ranges = spec.ranges ?? [];
  const markers = spec.markers ?? [];
  const cells = spec.cells ?? [];
  if (p && p.key === spec.key && p.el === el) {
    p.ranges = ranges;
    p.markers = markers;
    p.cells = cells;
    p.u.setData(data);
    return p;
  }
  if (p) destroy(name);
  p = { key: spec.key, el, ranges, markers, cells };
  const mode2 = spec.mode === 2;
  const opts = {
    title: spec.title,
    mode: spec.mode ?? 1,
    width: Math.max(240, el.clientWidth || 240),
    height: spec.height ?? 220,
    series: spec.series,
    axes: spec.axes,
    scales: { x: { time: false, ...(spec.scales?.x ?? {}) }, ...(spec.scales ?? {}) },
    legend: { show: spec.legend ?? !mode2 },
    cursor: mode2 ? { show: false } : { drag: { x: false, y: false } },
    hooks: { drawClear: [(u) => drawRanges(u, p), (u) => drawCells(u, p)], draw: [(u) => drawMarkers(u, p)] },
  };
  opts.scales.x.time = false;
  p.u = new uPlot(opts, data, el);
  p.resize = new ResizeObserver(() => {
    const width = Math.max(240, el.clientWidth);
    if (width !== p.u.width) p.u.setSize({ width, height: p.u.height });
  });
  p.resize.observe(el);
  plots[name] = p;
  return p;
}

// Destroy every plot whose name starts with `prefix` and is not in `keep` (e.g. the plots of
// the previous skill's DMP dimensions).
export function destroyOthers(prefix, keep) {
  for (const name of Object.keys(plots)) if (name.startsWith(prefix) && !keep.includes(name)) destroy(name);
}

export function destroy(name) {
  const p = plots[name];
  if (!p) return;
  p.resize.disconnect();
  p.u.destroy();
  delete plots[name];
}

export function redraw(name, { ranges, markers } = {}) {
  const p = plots[name];
  if (!p) return;
  if (ranges) p.ranges = ranges;
  if (markers) p.markers = markers;
  p.u.redraw(false, false);
}
