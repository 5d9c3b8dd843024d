// #/compare?runs=1,2,3[&baseline=2]: runs side by side. Their facts, scores (game runs: blocks
// placed per tower), summary metrics with each run's difference from a baseline run, and the
// parameters where they differ (all on request); a metric's curves (e.g. training ELBO) of every
// chosen run on one chart, and the game scores on another.

import { api } from "../api.js";
import { h, fill, num, card, errorBox } from "../dom.js";
import { lineChart, barChart } from "../charts.js";
import { flatten, show, scoresOf } from "./run.js";
import { RUN_FACTS } from "./runs.js";

export function render(root, route, lab) {
  const ids = (route.query.get("runs") ?? "")
    .split(/[\s,]+/)
    .map(Number)
    .filter((n) => Number.isInteger(n) && n > 0);
  const idsInput = h("input", { type: "text", testid: "compare-runs", value: ids.join(", "), placeholder: "run ids, e.g. 3, 5, 8" });
  const keyInput = h("input", { type: "text", testid: "compare-metric", value: route.query.get("metric") ?? "" });
  const allParams = h("input", { type: "checkbox", testid: "compare-all-params" });
  const go = () => {
    const list = idsInput.value.split(/[\s,]+/).filter(Boolean).join(",");
    const metric = keyInput.value.trim();
    lab.navigate(`/compare?runs=${list}${metric ? `&metric=${encodeURIComponent(metric)}` : ""}`);
  };
  const tableSlot = h("div", { testid: "compare-table-slot" });
  const chartSlot = h("div", { testid: "compare-chart-slot" });
  const scoreSlot = h("div", { testid: "compare-scores-slot" });
  const paramSlot = h("div", { testid: "compare-params-slot" });
  const summarySlot = h("div", { testid: "compare-summary-slot" });
  const baselineId = Number(route.query.get("baseline")) || ids[0];
  root.append(
    h("h1", { testid: "compare-page" }, "Compare runs"),
    card(
      null,
      {},
      h(
        "form",
        {
          class: "filters",
          onsubmit: (e) => {
            e.preventDefault();
            go();
          },
        },
        h("label", { class: "field inline wide" }, h("span", { class: "label" }, "Runs"), idsInput),
        h("label", { class: "field inline" }, h("span", { class: "label" }, "Metric"), keyInput),
        h("button", { type: "submit", class: "primary" }, "Compare"),
        h("span", { class: "muted small" }, "or tick runs on ", h("a", { href: "#/runs" }, "the runs page")),
      ),
    ),
    h("div", { class: "grid-2" }, card("Metric curves", {}, chartSlot), card("Game scores (blocks placed)", {}, scoreSlot)),
    card("Side by side", {}, tableSlot, h("h3", {}, "Summary metrics against a baseline"), summarySlot, h("h3", {}, "Parameters"), h("label", { class: "check small" }, allParams, " show every parameter (not only those that differ)"), paramSlot),
  );
  if (ids.length < 1) {
    fill(tableSlot, h("p", { class: "muted" }, "choose two or more runs"));
    return undefined;
  }
  let stopped = false;
  load();

  async function load() {
    let runs;
    try {
      runs = await Promise.all(ids.map((id) => api(`/runs/${id}`)));
    } catch (err) {
      fill(tableSlot, errorBox(err.message, "compare-error"));
      return;
    }
    const extractions = await Promise.all(runs.map((r) => api(`/runs/${r.id}/extractions`).catch(() => [])));
    if (stopped) return;
    // results and summaries are the runs' own, from the trial database (they outlast the jobs)
    const results = runs.map((r) => r.result ?? null);
    const scores = extractions.map((ex, i) => (runs[i].kind === "game" ? scoresOf(ex) : null));
    const meanOf = (s) => (s && s.length ? s.reduce((a, [, v]) => a + v, 0) / s.length : null);

    const facts = [
      ...RUN_FACTS,
      ["Extractions", (_, i) => extractions[i].length],
      ["Placed", (_, i) => extractions[i].filter((e) => e.end === "placed").length],
      ["Score (mean)", (_, i) => (scores[i] ? num(meanOf(scores[i]), 3) : "—")],
      ["Scores per tower", (_, i) => (scores[i] ? scores[i].map(([, s]) => s).join(", ") : "—")],
      ["Expected max (mean)", (_, i) => show(results[i]?.expected_max_mean)],
      ["Fraction of max", (_, i) => show(results[i]?.fraction_of_max)],
      ["Samples", (_, i) => show(runs[i].summary?.samples ?? results[i]?.samples)],
      ["Pushes", (_, i) => show(runs[i].summary?.pushes)],
      ["Wall time (s)", (_, i) => show(runs[i].summary?.wall_s)],
      ["Samples to 90% of max", (_, i) => show(results[i]?.samples_to_90)],
    ];
    const flat = runs.map((r) => new Map(flatten(r.params)));
    const keys = [...new Set(flat.flatMap((m) => [...m.keys()]))].sort();
    const differs = (k) => new Set(flat.map((m) => JSON.stringify(m.get(k) ?? null))).size > 1;

    const header = () =>
      h(
        "tr",
        {},
        h("th", {}, ""),
        runs.map((r) => h("th", {}, h("a", { href: `#/runs/${r.id}` }, `run #${r.id}`))),
      );
    fill(
      tableSlot,
      h(
        "table",
        { class: "table compare", testid: "compare-table" },
        h("thead", {}, header()),
        h(
          "tbody",
          {},
          facts.map(([label, cell]) => h("tr", {}, h("th", {}, label), runs.map((r, i) => h("td", {}, cell(r, i))))),
        ),
      ),
    );
    const drawTable = () => {
      const paramKeys = allParams.checked ? keys : keys.filter(differs);
      const rows = paramKeys.map((k) =>
        h(
          "tr",
          { class: differs(k) ? "differs" : "" },
          h("th", {}, h("code", {}, k)),
          flat.map((m) => h("td", {}, show(m.get(k)))),
        ),
      );
      fill(
        paramSlot,
        h(
          "details",
          { open: rows.length <= 30 },
          h("summary", {}, allParams.checked ? `all ${keys.length} parameters` : `${paramKeys.length} of ${keys.length} parameters differ`),
          h("table", { class: "table compare", testid: "compare-params" }, h("thead", {}, header()), h("tbody", {}, rows)),
        ),
      );
    };
    allParams.addEventListener("change", drawTable);
    drawTable();
    drawSummary(runs);

    // the game scores: score per tower, one series a run
    const games = runs.map((r, i) => [r, scores[i]]).filter(([, s]) => s && s.length);
    fill(
      scoreSlot,
      games.length
        ? barChart(
            games.map(([r, s]) => ({ name: `run ${r.id}`, values: s.map(([, v]) => v) })),
            { yLabel: "blocks placed", testid: "compare-scores-chart" },
          )
        : h("p", { class: "muted" }, "no game run among these"),
    );

    // the metric curves
    const defaultKey = runs.some((r) => r.kind === "training")
      ? "elbo"
      : runs.some((r) => r.kind === "evaluation")
        ? "score/hma"
        : "";
    const key = keyInput.value.trim() || defaultKey;
    if (!keyInput.value && key) keyInput.value = key;
    if (!key) {
      fill(chartSlot, h("p", { class: "muted" }, "type a metric key (training runs record elbo)"));
      return;
    }
    const histories = await Promise.all(
      runs.map((r) => api(`/runs/${r.id}/metrics/${encodeURIComponent(key).replaceAll("%2F", "/")}`).catch(() => null)),
    );
    if (stopped) return;
    const series = histories
      .map((m, i) => ({ name: `run ${runs[i].id}`, points: (m?.points ?? []).map((p) => [p.step, p.value]) }))
      .filter((s) => s.points.length);
    fill(
      chartSlot,
      series.length
        ? lineChart(series, {
            xLabel: key.startsWith("score/") ? "training samples" : "step",
            yLabel: key,
            testid: "compare-chart",
            height: 300,
            logX: key.startsWith("score/"),
          })
        : h("p", { class: "muted", testid: "compare-chart-empty" }, `none of these runs recorded "${key}"`),
    );
  }

  /** Every summary metric of the runs, and each run's difference from the baseline run. */
  function drawSummary(runs) {
    const base = runs.find((r) => r.id === baselineId) ?? runs[0];
    const keys = [...new Set(runs.flatMap((r) => Object.keys(r.summary ?? {})))].sort();
    const chooser = h(
      "select",
      {
        testid: "compare-baseline",
        onchange: (e) => lab.navigate(`/compare?runs=${ids.join(",")}&baseline=${e.target.value}${keyInput.value ? `&metric=${encodeURIComponent(keyInput.value)}` : ""}`),
      },
      runs.map((r) => h("option", { value: String(r.id), selected: r.id === base.id }, `run ${r.id}`)),
    );
    const cell = (r, k) => {
      const v = r.summary?.[k];
      const b = base.summary?.[k];
      if (v === undefined) return "—";
      if (r.id === base.id || b === undefined) return num(v, 4);
      const d = v - b;
      return h("span", {}, num(v, 4), " ", h("span", { class: d > 0 ? "delta up" : d < 0 ? "delta down" : "delta", testid: `delta-${r.id}-${k}` }, `(${d > 0 ? "+" : ""}${num(d, 3)})`));
    };
    fill(
      summarySlot,
      h("label", { class: "field inline" }, h("span", { class: "label" }, "Baseline"), chooser),
      keys.length
        ? h(
            "table",
            { class: "table compare", testid: "compare-summary" },
            h("thead", {}, h("tr", {}, h("th", {}, ""), runs.map((r) => h("th", {}, r.id === base.id ? `run #${r.id} (baseline)` : `run #${r.id}`)))),
            h("tbody", {}, keys.map((k) => h("tr", {}, h("th", {}, h("code", {}, k)), runs.map((r) => h("td", {}, cell(r, k)))))),
          )
        : h("p", { class: "muted small" }, "these runs have no summary metrics"),
    );
  }

  return () => {
    stopped = true;
  };
}
