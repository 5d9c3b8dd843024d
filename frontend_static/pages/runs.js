// #/runs: the trial database's runs, filtered by kind, status, parameters and time, newest or
// oldest first, paged with limit/offset (the state lives in the hash, so a page is a link).
// Runs ticked here are compared on #/compare.

import { api } from "../api.js";
import { h, fill, pill, when, duration, table, card, errorBox } from "../dom.js";

const PAGE_SIZES = [20, 50, 100, 200];
/** Runs ticked for comparison, kept across pages and visits. */
export const selected = new Set();

/** What a run is about, in a few words, from its parameters. */
/** The facts shown of every run, as table columns [label, (run) => cell]: the runs list and the comparison share them. */
export const RUN_FACTS = [
  ["Kind", (r) => r.kind],
  ["Status", (r) => pill(r.status)],
  ["Session", (r) => r.session],
  ["Seed", (r) => r.seed ?? "—"],
  ["What", (r) => runSummary(r)],
  ["Created", (r) => when(r.created_at)],
  ["Took", (r) => (r.started_at ? duration(r.started_at, r.ended_at) : "—")],
];

export function runSummary(r) {
  const p = r.params ?? {};
  const bits = [];
  if (p.towers !== undefined) bits.push(`${p.towers} tower${p.towers === 1 ? "" : "s"}`);
  if (p.max_pushes !== undefined && p.max_pushes !== null) bits.push(`≤ ${p.max_pushes} pushes`);
  if (p.samples !== undefined && p.samples !== null) bits.push(`${p.samples} samples`);
  if (Array.isArray(p.exploration_runs)) bits.push(`on runs ${p.exploration_runs.join(", ")}`);
  if (p.model !== undefined) bits.push(`model ${p.model_run ? `run ${p.model_run}` : String(p.model).split("/").pop()}`);
  if (p.inference) bits.push(p.inference);
  return bits.join(" · ");
}

function readQuery(query) {
  const limit = Number(query.get("limit")) || 50;
  return {
    kind: query.get("kind") ?? "",
    status: query.get("status") ?? "",
    order: query.get("order") === "oldest" ? "oldest" : "newest",
    limit: Math.min(Math.max(1, limit), 499),
    offset: Math.max(0, Number(query.get("offset")) || 0),
    param: query.getAll("param"),
    since: query.get("since") ?? "",
    until: query.get("until") ?? "",
  };
}

function toHash(state) {
  const q = new URLSearchParams();
  for (const key of ["kind", "status", "since", "until"]) if (state[key]) q.set(key, state[key]);
  if (state.order !== "newest") q.set("order", state.order);
  if (state.limit !== 50) q.set("limit", String(state.limit));
  if (state.offset) q.set("offset", String(state.offset));
  for (const p of state.param) q.append("param", p);
  const text = q.toString();
  return `/runs${text ? `?${text}` : ""}`;
}

/** A datetime-local input's value as the API's ISO time (local time, with its zone). */
function isoOf(local) {
  if (!local) return "";
  const t = new Date(local);
  return Number.isNaN(t.getTime()) ? "" : t.toISOString();
}

export function render(root, route, lab) {
  const state = readQuery(route.query);
  const go = (changes) => lab.navigate(toHash({ ...state, ...changes }));
  const kinds = lab.schemas.enumValues("RunKind", ["exploration", "training", "game", "evaluation"]);
  const statuses = lab.schemas.enumValues("RunStatus", ["queued", "running", "finished", "failed", "cancelled", "interrupted"]);

  const select = (testid, value, options, onchange) =>
    h(
      "select",
      { testid, onchange: (e) => onchange(e.target.value) },
      options.map(([v, label]) => h("option", { value: v, selected: v === value }, label)),
    );
  const kindSel = select("runs-filter-kind", state.kind, [["", "any kind"], ...kinds.map((k) => [k, k])], (v) =>
    go({ kind: v, offset: 0 }),
  );
  const statusSel = select("runs-filter-status", state.status, [["", "any status"], ...statuses.map((s) => [s, s])], (v) =>
    go({ status: v, offset: 0 }),
  );
  const orderSel = select(
    "runs-order",
    state.order,
    [
      ["newest", "newest first"],
      ["oldest", "oldest first"],
    ],
    (v) => go({ order: v, offset: 0 }),
  );
  const sizeSel = select(
    "runs-limit",
    String(state.limit),
    PAGE_SIZES.map((n) => [String(n), `${n} a page`]),
    (v) => go({ limit: Number(v), offset: 0 }),
  );
  const paramInput = h("input", {
    type: "text",
    testid: "runs-filter-param",
    placeholder: "towers=1; inference=\"window\"",
    value: state.param.join("; "),
  });
  const localOf = (iso) => {
    const t = iso ? new Date(iso) : null;
    if (!t || Number.isNaN(t.getTime())) return "";
    return new Date(t.getTime() - t.getTimezoneOffset() * 60000).toISOString().slice(0, 16);
  };
  const sinceInput = h("input", { type: "datetime-local", testid: "runs-filter-since", value: localOf(state.since) });
  const untilInput = h("input", { type: "datetime-local", testid: "runs-filter-until", value: localOf(state.until) });
  const applyBtn = h("button", { type: "submit" }, "Apply");
  const filters = h(
    "form",
    {
      class: "filters",
      testid: "runs-filters",
      onsubmit: (e) => {
        e.preventDefault();
        const param = paramInput.value
          .split(";")
          .map((s) => s.trim())
          .filter(Boolean);
        go({ param, since: isoOf(sinceInput.value), until: isoOf(untilInput.value), offset: 0 });
      },
    },
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Kind"), kindSel),
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Status"), statusSel),
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Order"), orderSel),
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Page size"), sizeSel),
    h("label", { class: "field inline wide" }, h("span", { class: "label" }, "Parameters (KEY=JSON; …)"), paramInput),
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Created after"), sinceInput),
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Created before"), untilInput),
    applyBtn,
    h("a", { href: "#/runs", class: "small" }, "clear"),
  );

  const results = h("div", { testid: "runs-results" }, h("p", { class: "muted" }, "loading…"));
  const pager = h("div", { class: "pager", testid: "runs-pager" });
  const compareBtn = h("button", { type: "button", class: "primary", testid: "runs-compare" });
  const clearSel = h("button", { type: "button", class: "link small" }, "clear selection");
  const showSelection = () => {
    compareBtn.textContent = `Compare selected (${selected.size})`;
    compareBtn.disabled = selected.size < 2;
  };
  compareBtn.addEventListener("click", () => lab.navigate(`/compare?runs=${[...selected].sort((a, b) => a - b).join(",")}`));
  clearSel.addEventListener("click", () => {
    selected.clear();
    for (const box of results.querySelectorAll("input[type=checkbox]")) box.checked = false;
    showSelection();
  });
  showSelection();

  root.append(
    h("div", { class: "page-head" }, h("h1", {}, "Runs"), h("div", { class: "buttons" }, clearSel, compareBtn)),
    card(null, {}, filters),
    card(null, {}, pager, results),
  );

  const page = Math.floor(state.offset / state.limit) + 1;
  api("/runs", {
    query: {
      kind: state.kind,
      status: state.status,
      order: state.order,
      limit: state.limit + 1,
      offset: state.offset,
      param: state.param,
      since: state.since,
      until: state.until,
    },
  })
    .then((doc) => {
      const more = doc.runs.length > state.limit;
      const runs = doc.runs.slice(0, state.limit);
      const first = state.offset + 1;
      const last = state.offset + runs.length;
      const jump = h("input", { type: "number", min: 1, value: String(page), class: "page-input", testid: "runs-page-input" });
      fill(
        pager,
        h("button", { type: "button", testid: "runs-first", disabled: state.offset === 0, onclick: () => go({ offset: 0 }) }, "« first"),
        h(
          "button",
          {
            type: "button",
            testid: "runs-prev",
            disabled: state.offset === 0,
            onclick: () => go({ offset: Math.max(0, state.offset - state.limit) }),
          },
          "‹ previous",
        ),
        h("span", { testid: "runs-page", dataset: { page: String(page) } }, `page ${page}`),
        h("button", { type: "button", testid: "runs-next", disabled: !more, onclick: () => go({ offset: state.offset + state.limit }) }, "next ›"),
        h(
          "form",
          {
            class: "inline",
            onsubmit: (e) => {
              e.preventDefault();
              const n = Math.max(1, Math.floor(Number(jump.value) || 1));
              go({ offset: (n - 1) * state.limit });
            },
          },
          " go to page ",
          jump,
        ),
        h("span", { class: "muted", testid: "runs-range" }, runs.length ? `runs ${first}–${last}${more ? " of more" : ""}` : ""),
      );
      fill(
        results,
        table(
          [
            [
              "",
              (r) =>
                h("input", {
                  type: "checkbox",
                  testid: `run-select-${r.id}`,
                  checked: selected.has(r.id),
                  title: "compare",
                  onchange: (e) => {
                    if (e.target.checked) selected.add(r.id);
                    else selected.delete(r.id);
                    showSelection();
                  },
                }),
            ],
            ["Run", (r) => h("a", { href: `#/runs/${r.id}`, testid: `run-link-${r.id}` }, `#${r.id}`)],
            ...RUN_FACTS,
          ],
          runs,
          {
            testid: "runs-table",
            rowTestid: (r) => `run-row-${r.id}`,
            empty: state.offset ? "no runs on this page" : "no runs match",
          },
        ),
      );
    })
    .catch((err) => fill(results, errorBox(err.message)));
}
