// The service's public JSON API, as any script would call it, with the tab's bearer token.
// The token lives in sessionStorage (this tab only) and only ever travels in the
// Authorization header, never in a URL.

const TOKEN_KEY = "gpdmp-api-token";
// The API lives one level above the page (/ui/ -> /), so a path prefix in front works too.
const ROOT = new URL("../", document.baseURI);

export class ApiError extends Error {
  constructor(status, detail) {
    super(`${status}: ${typeof detail === "string" ? detail : JSON.stringify(detail)}`);
    this.status = status;
    this.detail = detail;
  }
}

let pendingToken = null;  // one dialog for every request that hit a 401 at the same time

function askToken(message) {
  pendingToken ??= new Promise((resolve) => {
    const dialog = document.getElementById("token-dialog");
    const form = document.getElementById("token-form");
    const input = document.getElementById("token-input");
    document.getElementById("token-message").textContent = message;
    input.value = "";
    form.onsubmit = (event) => {
      event.preventDefault();
      const token = input.value.trim();
      if (!token) return;
      sessionStorage.setItem(TOKEN_KEY, token);
      dialog.close();
      pendingToken = null;
      resolve();
      // Another token may have another scope: the page asks GET /auth/me again (main.js).
      document.dispatchEvent(new Event("gpdmp-token"));
    };
    dialog.showModal();
    input.focus();
  });
  return pendingToken;
}

export function apiUrl(path, params = {}) {
  const url = new URL(path.replace(/^\//, ""), ROOT);
  for (const [name, value] of Object.entries(params)) {
    if (value !== undefined && value !== null && value !== "") url.searchParams.set(name, value);
  }
  return url;
}

// GET/POST a JSON endpoint; a 401 asks for the token (once for all callers) and retries.
export async function api(path, { method = "GET", params, body, signal } = {}) {
  const url = apiUrl(path, params);
  for (;;) {
    const headers = { Accept: "application/json" };
    const token = sessionStorage.getItem(TOKEN_KEY);
    if (token) headers.Authorization = `Bearer ${token}`;
    if (body !== undefined) headers["Content-Type"] = "application/json";
    const response = await fetch(url, {
      method, headers, signal, body: body === undefined ? undefined : JSON.stringify(body),
    });
    if (response.status === 401) {
      if (token && sessionStorage.getItem(TOKEN_KEY) === token) sessionStorage.removeItem(TOKEN_KEY);
      await askToken(token ? "The service refused that token; enter its API token."
        : "This service needs its API token (GPDMP_API_TOKEN).");
      continue;
    }
    const data = response.status === 204 ? null : await response.json().catch(() => null);
    if (!response.ok) throw new ApiError(response.status, data?.detail ?? response.statusText);
    return data;
  }
}

// Every item of a keyset-paginated list ({items, next_after}), up to maxPages pages of `limit`.
export async function apiAll(path, params = {}, { limit = 500, maxPages = 20 } = {}) {
  const items = [];
  let after;
  for (let page = 0; page < maxPages; page++) {
    const data = await api(path, { params: { ...params, after, limit } });
    items.push(...data.items);
    if (data.next_after === null || data.next_after === undefined) break;
    after = data.next_after;
  }
  return items;
}

// Save what a GET endpoint answers as a JSON file (a primitive, a model version): fetched with
// the tab's token like every call, so it works against a token-protected service too.
export async function download(path, params, filename) {
  const data = await api(path, { params });
  const url = URL.createObjectURL(new Blob([JSON.stringify(data, null, 2)], { type: "application/json" }));
  const link = Object.assign(document.createElement("a"), { href: url, download: filename });
  document.body.append(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}
