// The public HTTP API as the viewer uses it: JSON reads, problem+json errors, an API key.
//
// Every URL is relative to the page (/viewer/x.html -> ../v1/...), so the viewer works
// behind a proxy that mounts the service under a prefix.

const KEY_STORAGE = "brdf-api-key";

/** The API's base URL (ends with "/v1/"). */
export const API_BASE = new URL("../v1/", document.baseURI);

/** An error answered by the API, with the problem's title and detail. */
export class ApiError extends Error {
  constructor(status, title, detail, url) {
    super(detail ? `${title}: ${detail}` : title);
    this.status = status;
    this.title = title;
    this.detail = detail;
    this.url = url;
  }
}

/** The API key kept for this browser tab (sessionStorage), or null. */
export function apiKey() {
  return sessionStorage.getItem(KEY_STORAGE);
}

/** Keep (or, with an empty value, forget) the API key for this tab. */
export function setApiKey(value) {
  if (value) sessionStorage.setItem(KEY_STORAGE, value);
  else sessionStorage.removeItem(KEY_STORAGE);
}

/** Headers every request carries (the key, when one is kept). */
export function authHeaders() {
  const key = apiKey();
  return key ? { Authorization: `Bearer ${key}` } : {};
}

/** The absolute URL of an API path such as "rigs/abc" (query from a plain object). */
export function apiUrl(path, query = undefined) {
  const url = new URL(path.replace(/^\/+/, ""), API_BASE);
  for (const [name, value] of Object.entries(query ?? {})) {
    if (value !== undefined && value !== null) url.searchParams.set(name, String(value));
  }
  return url;
}

async function problemOf(response) {
  const type = response.headers.get("content-type") ?? "";
  if (type.includes("json")) {
    try {
      const body = await response.json();
      return [body.title ?? response.statusText, body.detail ?? ""];
    } catch {
      // fall through: not the JSON it claimed to be
    }
  }
  return [response.statusText || `HTTP ${response.status}`, ""];
}

/** Fetch an API path; throws ApiError for a non-2xx answer. */
export async function apiFetch(path, { query, ...init } = {}) {
  const url = apiUrl(path, query);
  const headers = { Accept: "application/json", ...authHeaders(), ...(init.headers ?? {}) };
  let response;
  try {
    response = await fetch(url, { ...init, headers });
  } catch (error) {
    throw new ApiError(0, "The service does not answer", String(error.message ?? error), url);
  }
  if (!response.ok) {
    const [title, detail] = await problemOf(response);
    throw new ApiError(response.status, title, detail, url);
  }
  return response;
}

/** GET a JSON resource. */
export async function getJSON(path, query = undefined) {
  const response = await apiFetch(path, { query });
  return response.json();
}

/** Every item of a paged list endpoint (follows limit/offset until total). */
export async function getAll(path, pageSize = 200) {
  const items = [];
  for (let offset = 0; ; offset += pageSize) {
    const page = await getJSON(path, { limit: pageSize, offset });
    items.push(...page.items);
    if (page.items.length === 0 || items.length >= page.total) return items;
  }
}

/** A query parameter of the page's own URL (e.g. ?id=...), or null. */
export function pageParam(name) {
  return new URLSearchParams(window.location.search).get(name);
}
