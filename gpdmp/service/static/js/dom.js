// Small DOM helpers: elements from data, number formatting.

export const $ = (selector, root = document) => root.querySelector(selector);

// h("td", {class: "x", dataset: {id: 1}}, "text", child) -> element
export function h(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [name, value] of Object.entries(attrs)) {
    if (value === undefined || value === null || value === false) continue;
    if (name === "dataset") Object.assign(node.dataset, value);
    else if (name.startsWith("on")) node.addEventListener(name.slice(2), value);
    // Through the CSSOM: a style attribute would break the page's Content-Security-Policy
    // (style-src 'self', no 'unsafe-inline'; gpdmp.service.headers).
    else if (name === "style") node.style.cssText = value;
    else node.setAttribute(name, value === true ? "" : value);
  }
  for (const child of children.flat()) {
    if (child === undefined || child === null) continue;
    node.append(child instanceof Node ? child : String(child));
  }
  return node;
}

export function fill(tbody, rows) {
  tbody.replaceChildren(...rows);
}

export const num = (x, digits = 3) =>
  x === null || x === undefined || !Number.isFinite(x) ? "-" : x.toFixed(digits);

export const orders = (o) =>
  o ? Object.entries(o).map(([dim, p]) => `${dim}: ${p}`).join(", ") : "-";

export const when = (iso) => (iso ? new Date(iso).toLocaleString() : "-");

export function debounce(fn, ms) {
  let timer;
  return (...args) => {
    clearTimeout(timer);
    timer = setTimeout(() => fn(...args), ms);
  };
}

export function setStatus(text, kind = "") {
  const status = $("#status");
  status.textContent = text;
  status.className = kind;
}
