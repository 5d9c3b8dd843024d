// The API's own limits, read from /openapi.json: each request body's fields (type, range, pattern,
// nullability, default) so the dashboard's forms check what the API will check.

import { api } from "./api.js";

export class Schemas {
  constructor(doc) {
    this.doc = doc;
    this.models = doc?.components?.schemas ?? {};
    this.paths = doc?.paths ?? {};
  }

  static async load() {
    return new Schemas(await api("/openapi.json"));
  }

  /** Whether the API has `path` (e.g. "/api/v1/runs/{run_id}/recording"), for `method`. */
  has(path, method = "get") {
    return Boolean(this.paths[path]?.[method]);
  }

  /** An enum's values by component name (e.g. "RunKind"), or `fallback`. */
  enumValues(name, fallback = []) {
    return this.models[name]?.enum ?? fallback;
  }

  /** The field `prop` of model `model`, flattened: {type, nullable, minimum, maximum, enum,
   * pattern, maxItems, items, default, title, required, description}. */
  field(model, prop) {
    const m = this.models[model];
    const raw = m?.properties?.[prop];
    if (!raw) return { type: "string", nullable: true, title: prop, required: false };
    let spec = { ...raw };
    let nullable = false;
    if (Array.isArray(raw.anyOf)) {
      const kinds = raw.anyOf.filter((s) => s.type !== "null");
      nullable = kinds.length < raw.anyOf.length;
      spec = { ...raw, ...(kinds[0] ?? {}) };
      delete spec.anyOf;
    }
    if (spec.$ref) spec = { ...spec, ...this.models[spec.$ref.split("/").pop()] };
    return {
      ...spec,
      nullable,
      required: (m.required ?? []).includes(prop),
    };
  }
}

/** Parse the text `raw` of a form field against `spec`; returns {value} or {error}. `value`
 * undefined means "leave it out" (the API's default). */
export function parseField(spec, raw, label) {
  const text = typeof raw === "string" ? raw.trim() : raw;
  if (spec.type === "boolean") return { value: Boolean(raw) };
  if (text === "" || text === null || text === undefined || (Array.isArray(text) && !text.length)) {
    if (spec.nullable) return { value: null };
    if (spec.required) return { error: `${label} is required` };
    return { value: undefined };
  }
  if (spec.type === "integer" || spec.type === "number") {
    const n = Number(text);
    if (!Number.isFinite(n)) return { error: `${label} must be a number` };
    if (spec.type === "integer" && !Number.isInteger(n)) return { error: `${label} must be a whole number` };
    const bad = rangeError(spec, n, label);
    return bad ? { error: bad } : { value: n };
  }
  if (spec.type === "array") {
    const parts = Array.isArray(text)
      ? text
      : String(text)
          .split(/[\s,]+/)
          .filter(Boolean);
    const itemSpec = spec.items ?? { type: "string" };
    const values = [];
    for (const part of parts) {
      const one = parseField({ ...itemSpec, required: true }, part, `each of ${label}`);
      if (one.error) return one;
      values.push(one.value);
    }
    if (spec.maxItems !== undefined && values.length > spec.maxItems) {
      return { error: `${label}: at most ${spec.maxItems} values` };
    }
    if (spec.minItems !== undefined && values.length < spec.minItems) {
      return { error: `${label}: at least ${spec.minItems} values` };
    }
    return { value: values.length || !spec.nullable ? values : null };
  }
  if (spec.enum && !spec.enum.includes(text)) return { error: `${label} must be one of ${spec.enum.join(", ")}` };
  if (spec.pattern && !new RegExp(spec.pattern).test(text)) {
    // in words: the field's own description, not its regular expression
    return { error: spec.description ? `${label}: ${spec.description}, not "${text}"` : `${label}: "${text}" is not of the expected form` };
  }
  if (spec.maxLength !== undefined && text.length > spec.maxLength) {
    return { error: `${label}: at most ${spec.maxLength} characters` };
  }
  return { value: text };
}

function rangeError(spec, n, label) {
  if (spec.minimum !== undefined && n < spec.minimum) return `${label} must be at least ${spec.minimum}`;
  if (spec.maximum !== undefined && n > spec.maximum) return `${label} must be at most ${spec.maximum}`;
  if (spec.exclusiveMinimum !== undefined && n <= spec.exclusiveMinimum) {
    return `${label} must be more than ${spec.exclusiveMinimum}`;
  }
  if (spec.exclusiveMaximum !== undefined && n >= spec.exclusiveMaximum) {
    return `${label} must be less than ${spec.exclusiveMaximum}`;
  }
  return null;
}

/** The range of `spec` in words, for a field's hint: "1 – 100", "≥ 2", "optional". */
export function rangeHint(spec) {
  const parts = [];
  if (spec.minimum !== undefined && spec.maximum !== undefined) parts.push(`${spec.minimum} – ${spec.maximum}`);
  else if (spec.minimum !== undefined) parts.push(`≥ ${spec.minimum}`);
  else if (spec.maximum !== undefined) parts.push(`≤ ${spec.maximum}`);
  if (spec.maxItems !== undefined) parts.push(`≤ ${spec.maxItems} values`);
  if (spec.nullable) parts.push("optional");
  return parts.join(", ");
}
