// The lab's REST API (/api/v1): JSON requests whose refusals become ApiError with the API's message.

export const API = "/api/v1";

/** A refused or failed request: `status` is the HTTP status, `message` what the API said was wrong. */
export class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

/** The API's `detail`: what was wrong, in words (every error answer has one, server/api/errors.py). */
export function detailMessage(detail) {
  return typeof detail === "string" ? detail : JSON.stringify(detail);
}

/** `method` `path` (under /api/v1) with a JSON body; resolves to the parsed answer (null for 204). */
export async function api(path, { method = "GET", body, query } = {}) {
  let url = path.startsWith("/") && !path.startsWith(API) && !path.startsWith("/openapi") ? API + path : path;
  if (query) {
    const qs = new URLSearchParams();
    for (const [key, value] of Object.entries(query)) {
      if (value === null || value === undefined || value === "") continue;
      for (const v of Array.isArray(value) ? value : [value]) qs.append(key, String(v));
    }
    const text = qs.toString();
    if (text) url += `?${text}`;
  }
  const init = { method, headers: {} };
  if (body !== undefined) {
    init.headers["content-type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(url, init);
  } catch (err) {
    throw new ApiError(0, `the server did not answer (${err.message})`);
  }
  if (response.status === 204) return null;
  const text = await response.text();
  let doc = null;
  try {
    doc = text ? JSON.parse(text) : null;
  } catch {
    doc = null;
  }
  if (!response.ok) {
    const message = doc && doc.detail !== undefined ? detailMessage(doc.detail) : text || response.statusText;
    throw new ApiError(response.status, `${response.status}: ${message}`);
  }
  return doc;
}
