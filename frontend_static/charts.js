// The dashboard's charts: interactive line, bar and interval charts drawn by uPlot (vendored
// under vendor/uplot, nothing fetched at run time), the live push traces, and the labelled
// belief bars.

import { h, num } from "./dom.js";
import uPlot from "./vendor/uplot/uPlot.esm.js";

export const PALETTE = ["#2563eb", "#dc2626", "#16a34a", "#9333ea", "#ea580c", "#0891b2", "#ca8a04", "#db2777"];

/** The colour of concept `i` in every belief view (bars, legends). */
export const CONCEPT_COLOURS = ["#94a3b8", "#ef4444", "#22c55e", "#f59e0b", "#6366f1", "#14b8a6"];

/** A number as the charts show it: 4 significant digits, a dash for none. */
const show = (v) => (v === null || v === undefined || !Number.isFinite(v) ? "—" : num(v, 4));

/** The chart's holder: a div carrying the testid and what tests and people read of it. */
function holder(testid, dataset) {
  return h("div", { class: "chart", testid, role: "img", dataset });
}

/**
 * An interactive line chart (uPlot): hover values in the legend, drag to zoom (double-click
 * resets), optional log x axis, and a cursor shared by every chart of the same `sync` key.
 * series: [{name, points: [[x, y], ...], colour?}]; options: width, height, xLabel, yLabel,
 * testid, title, logX, dashed (series names drawn dashed), sync. Points need not be sorted;
 * non-finite ones (and x <= 0 on a log axis) are skipped.
 */
export function lineChart(
  series,
  { width = 760, height = 280, xLabel = "", yLabel = "", testid, title, logX = false, dashed = [], sync } = {},
) {
  const clean = series.map((s) =>
    s.points
      .filter((p) => Number.isFinite(p[0]) && Number.isFinite(p[1]) && (!logX || p[0] > 0))
      .sort((a, b) => a[0] - b[0]),
  );
  const points = clean.reduce((n, pts) => n + pts.length, 0);
  const el = holder(testid, { series: String(series.length), points: String(points) });
  const tables = clean.map((pts) => [pts.map((p) => p[0]), pts.map((p) => p[1])]);
  const data = tables.length ? uPlot.join(tables) : [[]];
  const opts = {
    width,
    height,
    title,
    scales: { x: { time: false, distr: logX ? 3 : 1 } },
    axes: [
      // a log axis keeps uPlot's own labels (1, 2, 5 x 10^k where they fit)
      logX ? { label: xLabel } : { label: xLabel, values: (u, splits) => splits.map((v) => num(v, 3)) },
      { label: yLabel, values: (u, splits) => splits.map((v) => num(v, 3)), size: 60 },
    ],
    series: [
      { label: xLabel || "x", value: (u, v) => show(v) },
      ...series.map((s, i) => ({
        label: s.name,
        stroke: s.colour ?? PALETTE[i % PALETTE.length],
        width: 1.6,
        dash: dashed.includes(s.name) ? [6, 4] : undefined,
        spanGaps: true,
        points: { show: clean[i].length < 40 },
        value: (u, v) => show(v),
      })),
    ],
    cursor: { sync: sync ? { key: sync } : undefined, drag: { x: true, y: false } },
    legend: { live: true },
  };
  el._plot = new uPlot(opts, data, el);
  return el;
}

/** Category positions 0 .. n-1 on the x axis, labelled by `names`. */
function categoryAxis(names, label) {
  return {
    label,
    splits: () => names.map((_, i) => i),
    values: (u, splits) => splits.map((i) => names[i] ?? ""),
  };
}

/**
 * One bar a group (its mean) with a dot for each of its values: e.g. a run's game scores, one
 * dot a tower. groups: [{name, values}]; options: width, height, yLabel, testid.
 */
export function barChart(groups, { width = 760, height = 280, yLabel = "", testid } = {}) {
  const el = holder(testid, { groups: String(groups.length) });
  const names = groups.map((g) => g.name);
  const finite = groups.map((g) => g.values.filter(Number.isFinite));
  const means = finite.map((v) => (v.length ? v.reduce((a, b) => a + b, 0) / v.length : null));
  const most = Math.max(0, ...finite.map((v) => v.length));
  const xs = groups.map((_, i) => i);
  const dots = Array.from({ length: most }, (_, k) => finite.map((v) => (k < v.length ? v[k] : null)));
  const all = finite.flat();
  const top = Math.max(1, ...all) * 1.08;
  const bottom = Math.min(0, ...all) * 1.08;
  const opts = {
    width,
    height,
    scales: { x: { time: false, range: [-0.5, Math.max(0.5, groups.length - 0.5)] }, y: { range: [bottom, top] } },
    axes: [categoryAxis(names, ""), { label: yLabel, size: 60, values: (u, splits) => splits.map((v) => num(v, 3)) }],
    series: [
      { label: "group", value: (u, i) => names[i] ?? "—" },
      {
        label: "mean",
        stroke: PALETTE[0],
        fill: "rgba(37, 99, 235, 0.3)",
        paths: uPlot.paths.bars({ size: [0.6, 90] }),
        points: { show: false },
        value: (u, v) => show(v),
      },
      ...dots.map((_, k) => ({
        label: k ? "" : "each",
        stroke: PALETTE[1],
        paths: () => null,
        points: { show: true, size: 6, fill: PALETTE[1] },
        value: (u, v) => show(v),
      })),
    ],
    legend: { live: true },
    cursor: { drag: { x: false, y: false } },
  };
  el._plot = new uPlot(opts, [xs, means, ...dots], el);
  return el;
}

/**
 * Each group's mean with its 95% interval as a whisker. groups: [{name, mean, lo, hi}] (lo and
 * hi null when the group has under two values); options: width, height, yLabel, testid.
 */
export function intervalChart(groups, { width = 760, height = 280, yLabel = "", testid } = {}) {
  const el = holder(testid, { groups: String(groups.length) });
  const names = groups.map((g) => g.name);
  const values = groups.flatMap((g) => [g.mean, g.lo, g.hi]).filter(Number.isFinite);
  const lo = Math.min(...values);
  const hi = Math.max(...values);
  const pad = hi > lo ? (hi - lo) * 0.1 : Math.abs(hi) * 0.1 || 1;
  const whiskers = (u) => {
    const { ctx } = u;
    ctx.save();
    ctx.strokeStyle = PALETTE[0];
    ctx.lineWidth = 2 * devicePixelRatio;
    groups.forEach((g, i) => {
      if (!Number.isFinite(g.lo) || !Number.isFinite(g.hi)) return;
      const x = u.valToPos(i, "x", true);
      const cap = 8 * devicePixelRatio;
      const [y0, y1] = [u.valToPos(g.lo, "y", true), u.valToPos(g.hi, "y", true)];
      ctx.beginPath();
      ctx.moveTo(x, y0);
      ctx.lineTo(x, y1);
      for (const y of [y0, y1]) {
        ctx.moveTo(x - cap, y);
        ctx.lineTo(x + cap, y);
      }
      ctx.stroke();
    });
    ctx.restore();
  };
  const opts = {
    width,
    height,
    scales: { x: { time: false, range: [-0.5, Math.max(0.5, groups.length - 0.5)] }, y: { range: [lo - pad, hi + pad] } },
    axes: [categoryAxis(names, ""), { label: yLabel, size: 60, values: (u, splits) => splits.map((v) => num(v, 3)) }],
    series: [
      { label: "group", value: (u, i) => names[i] ?? "—" },
      { label: "mean", stroke: PALETTE[0], paths: () => null, points: { show: true, size: 9, fill: PALETTE[0] }, value: (u, v) => show(v) },
      { label: "95% low", show: true, stroke: "transparent", paths: () => null, points: { show: false }, value: (u, v) => show(v) },
      { label: "95% high", show: true, stroke: "transparent", paths: () => null, points: { show: false }, value: (u, v) => show(v) },
    ],
    hooks: { draw: [whiskers] },
    legend: { live: true },
    cursor: { drag: { x: false, y: false } },
  };
  const data = [groups.map((_, i) => i), groups.map((g) => g.mean), groups.map((g) => g.lo), groups.map((g) => g.hi)];
  el._plot = new uPlot(opts, data, el);
  return el;
}

/**
 * Labelled belief bars: one per concept, in the API's concept order. `update(belief)` takes
 * {concept name: probability} (or null: no belief yet); the element carries data-updates (how
 * many beliefs it has shown) and each bar data-concept / data-p.
 */
export class BeliefBars {
  constructor(concepts, testid = "belief-bars") {
    this.concepts = concepts;
    this.updates = 0;
    this.bars = concepts.map((name, i) => {
      const fillEl = h("div", { class: "belief-fill", style: { background: CONCEPT_COLOURS[i % CONCEPT_COLOURS.length] } });
      const value = h("span", { class: "belief-value" }, "—");
      const row = h(
        "div",
        { class: "belief-row", testid: "belief-bar", dataset: { concept: name, p: "" } },
        h("span", { class: "belief-label" }, name),
        h("div", { class: "belief-track" }, fillEl),
        value,
      );
      return { row, fillEl, value };
    });
    this.note = h("p", { class: "note", testid: `${testid}-note` }, "no belief yet");
    this.el = h("div", { class: "belief-bars", testid, dataset: { updates: "0" } }, this.bars.map((b) => b.row), this.note);
  }

  update(belief) {
    if (!belief) {
      this.note.textContent = this.updates ? "this job streams no belief" : "no belief yet (this job streams none)";
      return;
    }
    this.updates += 1;
    this.el.dataset.updates = String(this.updates);
    let best = -1;
    let bestP = -1;
    this.concepts.forEach((name, i) => {
      const p = Number(belief[name] ?? 0);
      const bar = this.bars[i];
      bar.fillEl.style.width = `${(100 * Math.min(1, Math.max(0, p))).toFixed(1)}%`;
      bar.value.textContent = p.toFixed(3);
      bar.row.dataset.p = String(p);
      bar.row.classList.remove("best");
      if (p > bestP) {
        bestP = p;
        best = i;
      }
    });
    if (best >= 0) this.bars[best].row.classList.add("best");
    this.note.textContent = `most likely: ${this.concepts[best]} (${this.updates} updates)`;
  }
}

/** A rolling trace of the push: f_x, f_y (N) and the block's displacement (mm) over the last samples. */
export class PushTrace {
  constructor(capacity = 300, testid = "trace") {
    this.capacity = capacity;
    this.samples = [];
    this.el = h("div", { class: "trace", testid, dataset: { samples: "0" } });
    this.charts = null;
    this.draw();
  }

  add(sample) {
    this.samples.push(sample);
    if (this.samples.length > this.capacity) this.samples.splice(0, this.samples.length - this.capacity);
    this.el.dataset.samples = String(Number(this.el.dataset.samples) + 1);
  }

  clear() {
    this.samples = [];
    this.charts = null;
    this.draw();
  }

  draw() {
    if (!this.samples.length) {
      this.charts = null;
      this.el.replaceChildren(h("p", { class: "muted", testid: "trace-empty" }, "no push yet: start a job to see f_x, f_y and the displacement"));
      return;
    }
    const idx = this.samples.map((_, i) => i - this.samples.length + 1);
    const col = (f) => this.samples.map((s) => (Number.isFinite(f(s)) ? f(s) : null));
    const force = [idx, col((s) => s.force?.[0]), col((s) => s.force?.[1])];
    const disp = [idx, col((s) => s.displacement_mm), col((s) => s.perturbation_mm)];
    if (this.charts) {
      // the same two charts, new data: a live trace redraws, it is not rebuilt
      this.charts.force._plot.setData(force);
      this.charts.disp._plot.setData(disp);
      for (const c of [this.charts.force, this.charts.disp]) c.dataset.points = String(2 * idx.length);
      return;
    }
    const pairs = (data) => data.slice(1).map((ys) => ys.map((y, i) => [data[0][i], y]));
    const [fx, fy] = pairs(force);
    const [dx, dp] = pairs(disp);
    const options = { width: 520, height: 190, xLabel: "samples ago", sync: "trace" };
    this.charts = {
      force: lineChart(
        [
          { name: "f_x (N)", points: fx, colour: PALETTE[0] },
          { name: "f_y (N)", points: fy, colour: PALETTE[1] },
        ],
        { ...options, yLabel: "N", testid: "trace-force" },
      ),
      disp: lineChart(
        [
          { name: "displacement (mm)", points: dx, colour: PALETTE[2] },
          { name: "perturbation (mm)", points: dp, colour: PALETTE[3] },
        ],
        { ...options, yLabel: "mm", testid: "trace-displacement" },
      ),
    };
    this.el.replaceChildren(this.charts.force, this.charts.disp);
  }
}
