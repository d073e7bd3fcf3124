// What this tab's token may do: its name and scope (GET /auth/me) against the scope each
// operation declares in the OpenAPI document (x-required-scope). The page disables what the
// scope does not grant instead of letting the user meet a 403.
import { api } from "./api.js";
import { $ } from "./dom.js";

const SCOPE_KEY = "x-required-scope";

// {name, scope, grants} of the tab's token; name null when the service needs no token.
export async function whoami() {
  return api("/auth/me");
}

// Does `me` grant `method path` (as the OpenAPI document spells them, e.g. "post", "/jobs")?
export function allows(openapi, me, method, path) {
  const needed = openapi.paths[path]?.[method]?.[SCOPE_KEY];
  return needed === "public" || (needed !== undefined && me.grants.includes(needed));
}

export function show(me) {
  const node = $("#identity");
  node.textContent = me.name === null ? "no token needed"
    : `token ${me.name} \u00b7 scope ${me.scope}`;
  node.title = `may: ${me.grants.join(", ")}`;
  document.body.dataset.scope = me.scope;  // tests and styles read it
}
