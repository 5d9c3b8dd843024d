// A game's belief over its tower (GET /runs/{id}/tower-beliefs): per tower a grid of its layers
// (layer 0 at the bottom; left, middle, right), each block coloured by its P(loose) on the ramp
// the live 3D view uses (red stuck, amber unsure, green loose), its value on hover, and a slider
// over the pushes (the belief after k pushes) with the block pushed last outlined.

import { h, fill, num } from "./dom.js";

/** The ramp's ends and middle, 0-255 RGB: as server/live/viser_view.py colours the live tower. */
export const STUCK = [220, 38, 38];
export const UNSURE = [234, 179, 8];
export const LOOSE = [22, 163, 74];
const POSITIONS = ["left", "middle", "right"];

/** The colour of P(loose) `p` (0 to 1) on the ramp, as `rgb(r, g, b)`; null for none. */
export function looseColour(p) {
  if (p === null || p === undefined || !Number.isFinite(p)) return null;
  const t = Math.min(1, Math.max(0, p));
  const [from, to, f] = t < 0.5 ? [STUCK, UNSURE, 2 * t] : [UNSURE, LOOSE, 2 * t - 1];
  const c = from.map((a, i) => Math.round(a + (to[i] - a) * f));
  return `rgb(${c[0]}, ${c[1]}, ${c[2]})`;
}

/** The rows of a run's tower beliefs grouped by tower, in order: [{tower_id, tower_seed, rows}]. */
export function byTower(rows) {
  const towers = new Map();
  for (const r of rows) {
    if (!towers.has(r.tower_id)) towers.set(r.tower_id, { tower_id: r.tower_id, tower_seed: r.tower_seed, rows: [] });
    towers.get(r.tower_id).rows.push(r);
  }
  for (const t of towers.values()) t.rows.sort((a, b) => a.pushes - b.pushes);
  return [...towers.values()];
}

/** One tower's belief grid for its `k`-th recorded belief (`row`): a cell a block, top layer first. */
function grid(row, testid) {
  const layers = Math.ceil(row.loose.length / 3);
  const pushed = row.pushed ? 3 * row.pushed[0] + row.pushed[1] : -1;
  const cells = [];
  for (let layer = layers - 1; layer >= 0; layer--) {
    cells.push(h("span", { class: "tb-layer" }, String(layer)));
    for (let position = 0; position < 3; position++) {
      const index = 3 * layer + position;
      const p = row.loose[index];
      const colour = looseColour(p);
      const words = `layer ${layer}, ${POSITIONS[position]}: ${colour ? `P(loose) ${num(p, 3)}` : "no belief"}`;
      cells.push(
        h("span", {
          class: `tb-cell${colour ? "" : " none"}${index === pushed ? " pushed" : ""}`,
          style: colour ? { background: colour } : undefined,
          title: index === pushed ? `${words} (pushed last: ${row.pushed_end})` : words,
          testid: "tb-cell",
          dataset: { layer: String(layer), position: String(position), p: colour ? String(p) : "", pushed: index === pushed ? "1" : "0" },
        }),
      );
    }
  }
  return h("div", { class: "tb-grid", testid, dataset: { pushes: String(row.pushes), layers: String(layers) } }, cells);
}

/** What a belief heard last, in words. */
function caption(row) {
  if (!row.pushed) return `before the first push`;
  const [layer, position] = row.pushed;
  return `after ${row.pushes} push${row.pushes === 1 ? "" : "es"} · last: layer ${layer}, ${POSITIONS[position]} (${row.pushed_end})`;
}

/** One tower: its grid, a slider and step buttons over its beliefs (starting at the last). */
function towerView(tower) {
  const id = tower.tower_id;
  const last = tower.rows.length - 1;
  const gridSlot = h("div", {});
  const label = h("p", { class: "small", testid: `tower-belief-label-${id}` });
  const slider = h("input", { type: "range", min: "0", max: String(last), step: "1", value: String(last), testid: `tower-belief-k-${id}`, "aria-label": `belief of tower ${id} after k pushes` });
  const show = (i) => {
    const k = Math.min(last, Math.max(0, i));
    slider.value = String(k);
    fill(gridSlot, grid(tower.rows[k], `tower-belief-grid-${id}`));
    fill(label, caption(tower.rows[k]));
  };
  slider.addEventListener("input", () => show(Number(slider.value)));
  const step = (d, text, name) => h("button", { type: "button", class: "link", testid: `tower-belief-${name}-${id}`, onclick: () => show(Number(slider.value) + d) }, text);
  show(last);
  return h(
    "figure",
    { class: "tower-belief", testid: `tower-belief-${id}` },
    h("figcaption", {}, `tower ${id} (seed ${tower.tower_seed})`),
    gridSlot,
    h("div", { class: "tb-steps" }, step(-1, "‹", "prev"), slider, step(1, "›", "next")),
    label,
  );
}

/** The ramp's legend. */
function legend() {
  const stops = [0, 0.25, 0.5, 0.75, 1];
  return h(
    "p",
    { class: "small muted tb-legend" },
    "P(loose): ",
    stops.map((p) => [h("span", { class: "tb-swatch", style: { background: looseColour(p) } }), ` ${p} `]),
    "· stuck to loose; grey: no belief (above the playable layers); outlined: the block pushed last",
  );
}

/** A run's tower beliefs (the API's rows), one grid a tower; null when there are none. */
export function towerBeliefsView(rows) {
  const towers = byTower(rows);
  if (!towers.length) return null;
  return h("div", { testid: "tower-beliefs", dataset: { towers: String(towers.length) } }, legend(), h("div", { class: "tower-beliefs" }, towers.map(towerView)));
}
