// #/runs: the trial database's runs, filtered by kind, status, parameters (into them too:
// config.max_pushes=8) and time, sorted by any column or summary metric, paged with limit/offset,
// and grouped by a parameter with a metric's mean and 95% interval per group. The state lives
// in the hash, so a view is a link. Runs ticked here are compared on #/compare.

import { api } from "../api.js";
import { intervalChart } from "../charts.js";
import { h, fill, pill, when, duration, table, card, errorBox, num } from "../dom.js";

const PAGE_SIZES = [20, 50, 100, 200];
/** Summary metrics shown as columns until the user chooses others. */
const DEFAULT_COLUMNS = ["score_mean", "fraction_of_max", "samples", "pushes", "wall_s"];
/** Run columns the API sorts by (besides summary.<key>). */
const SORTS = [
  ["", "created (newest first)"],
  ["id", "run id"],
  ["kind", "kind"],
  ["status", "status"],
  ["ended_at", "ended"],
];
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
  const cols = query.get("cols");
  return {
    kind: query.get("kind") ?? "",
    status: query.get("status") ?? "",
    order: query.get("order") === "oldest" ? "oldest" : "newest",
    sort: query.get("sort") ?? "",
    asc: query.get("asc") === "1",
    cols: cols === null ? DEFAULT_COLUMNS : cols.split(",").filter(Boolean),
    group: query.get("group") ?? "",
    gmetric: query.get("gmetric") ?? "score_mean",
    limit: Math.min(Math.max(1, limit), 499),
    offset: Math.max(0, Number(query.get("offset")) || 0),
    param: query.getAll("param"),
    since: query.get("since") ?? "",
    until: query.get("until") ?? "",
  };
}

function toHash(state) {
  const q = new URLSearchParams();
  for (const key of ["kind", "status", "since", "until", "sort", "group"]) if (state[key]) q.set(key, state[key]);
  if (state.order !== "newest") q.set("order", state.order);
  if (state.asc) q.set("asc", "1");
  if (state.cols.join(",") !== DEFAULT_COLUMNS.join(",")) q.set("cols", state.cols.join(","));
  if (state.group && state.gmetric !== "score_mean") q.set("gmetric", state.gmetric);
  if (state.limit !== 50) q.set("limit", String(state.limit));
  if (state.offset) q.set("offset", String(state.offset));
  for (const p of state.param) q.append("param", p);
  const text = q.toString();
  return `/runs${text ? `?${text}` : ""}`;
}

/** A summary metric's value in a cell: a fraction as a percentage, seconds and counts as they are. */
function metricCell(key, value) {
  if (value === undefined || value === null) return "—";
  if (key.startsWith("fraction")) return `${num(100 * value, 3)}%`;
  return num(value, 4);
}

/** A datetime-local input's value as the API's ISO time (local time, with its zone). */
function isoOf(local) {
  if (!local) return "";
  const t = new Date(local);
  return Number.isNaN(t.getTime()) ? "" : t.toISOString();
}

export function render(root, route, lab) {
  const state = readQuery(route.query);
  // every control navigates with the parameter text as typed, applied or not: it survives them
  const typedParams = () =>
    paramInput.value
      .split(";")
      .map((t) => t.trim())
      .filter(Boolean);
  const go = (changes) => lab.navigate(toHash({ ...state, param: typedParams(), ...changes }));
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
    placeholder: "towers=1; config.max_pushes=8",
    value: state.param.join("; "),
  });
  const sortSel = h("select", { testid: "runs-sort", onchange: (e) => go({ sort: e.target.value, offset: 0 }) });
  const ascBox = h("input", { type: "checkbox", testid: "runs-sort-asc", checked: state.asc, onchange: (e) => go({ asc: e.target.checked, offset: 0 }) });
  const colsInput = h("input", {
    type: "text",
    testid: "runs-columns",
    value: state.cols.join(", "),
    title: "summary metrics to show as columns, comma-separated",
    onchange: (e) => go({ cols: e.target.value.split(",").map((t) => t.trim()).filter(Boolean) }),
  });
  const groupInput = h("input", {
    type: "text",
    testid: "runs-group",
    value: state.group,
    placeholder: "seed, config.max_pushes, samples …",
    onchange: (e) => go({ group: e.target.value.trim() }),
  });
  const gmetricSel = h("select", { testid: "runs-group-metric", onchange: (e) => go({ gmetric: e.target.value }) });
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
        go({ since: isoOf(sinceInput.value), until: isoOf(untilInput.value), offset: 0 });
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
  const view = h(
    "div",
    { class: "filters" },
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Sort by"), sortSel),
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Ascending"), ascBox),
    h("label", { class: "field inline wide" }, h("span", { class: "label" }, "Metric columns"), colsInput),
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Group by"), groupInput),
    h("label", { class: "field inline" }, h("span", { class: "label" }, "Group metric"), gmetricSel),
  );
  const groupsSlot = h("div", { testid: "runs-groups" });
  // the summary metrics runs have: sort options, the group metric, what columns can show
  api("/runs/summary-keys", { query: { kind: state.kind } })
    .then((keys) => {
      const known = [...new Set([...keys, ...state.cols])];
      const options = [...SORTS, ...known.map((k) => [`summary.${k}`, k])];
      if (state.sort && !options.some(([v]) => v === state.sort)) options.push([state.sort, state.sort]);
      fill(sortSel, options.map(([v, label]) => h("option", { value: v, selected: v === state.sort }, label)));
      const metrics = known.includes(state.gmetric) ? known : [...known, state.gmetric];
      fill(gmetricSel, metrics.map((k) => h("option", { value: k, selected: k === state.gmetric }, k)));
    })
    .catch((err) => fill(groupsSlot, errorBox(err.message)));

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
    card(null, {}, filters, view),
    state.group ? card(`Grouped by ${state.group}`, {}, groupsSlot) : null,
    card(null, {}, pager, results),
  );

  const filterQuery = { kind: state.kind, status: state.status, param: state.param, since: state.since, until: state.until };
  if (state.group) drawGroups(groupsSlot, state, filterQuery);
  const page = Math.floor(state.offset / state.limit) + 1;
  api("/runs", {
    query: {
      ...filterQuery,
      order: state.order,
      sort: state.sort,
      descending: state.sort ? String(!state.asc) : "",
      limit: state.limit,
      offset: state.offset,
    },
  })
    .then((doc) => {
      const runs = doc.runs;
      const more = state.offset + runs.length < doc.total;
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
        h(
          "span",
          { class: "muted", testid: "runs-range", dataset: { total: String(doc.total) } },
          runs.length ? `runs ${first}–${last} of ${doc.total.toLocaleString("en")}` : `none of ${doc.total.toLocaleString("en")}`,
        ),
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
            ...state.cols.map((key) => [sortHeader(key), (r) => metricCell(key, r.summary?.[key])]),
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

  /** A metric column's header: a click sorts by it (again: the other way). */
  function sortHeader(key) {
    const sorted = state.sort === `summary.${key}`;
    const arrow = sorted ? (state.asc ? " ▲" : " ▼") : "";
    return h(
      "button",
      {
        type: "button",
        class: "link",
        testid: `runs-sort-${key}`,
        title: `sort by ${key}`,
        onclick: () => go({ sort: `summary.${key}`, asc: sorted ? !state.asc : false, offset: 0 }),
      },
      `${key}${arrow}`,
    );
  }
}

/** The runs grouped by a parameter: per value the runs, a metric's mean and 95% interval, as a
 * table and a chart. */
async function drawGroups(slot, state, filterQuery) {
  fill(slot, h("p", { class: "muted" }, "grouping…"));
  try {
    const doc = await api("/runs/groups", { query: { ...filterQuery, by: state.group, metric: `summary.${state.gmetric}` } });
    const label = (g) => (g.value === null ? "(none)" : typeof g.value === "object" ? JSON.stringify(g.value) : String(g.value));
    const interval = (g) => (g.ci_low === null ? "—" : `[${num(g.ci_low, 3)}, ${num(g.ci_high, 3)}]`);
    const withMean = doc.groups.filter((g) => g.mean !== null);
    fill(
      slot,
      table(
        [
          [state.group, (g) => label(g)],
          ["Runs", (g) => g.runs],
          [`With ${state.gmetric}`, (g) => g.with_metric],
          [`Mean ${state.gmetric}`, (g) => metricCell(state.gmetric, g.mean)],
          ["95% interval", (g) => interval(g)],
        ],
        doc.groups,
        { testid: "runs-groups-table", empty: "no runs match" },
      ),
      withMean.length
        ? intervalChart(
            withMean.map((g) => ({ name: label(g), mean: g.mean, lo: g.ci_low, hi: g.ci_high })),
            { yLabel: `${state.gmetric} (mean, 95% interval)`, testid: "runs-groups-chart" },
          )
        : h("p", { class: "muted small" }, `no run of these groups has ${state.gmetric}`),
    );
  } catch (err) {
    fill(slot, errorBox(err.message));
  }
}
