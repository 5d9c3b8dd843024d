// #/runs/{id}: one run. Its facts and parameters, what its job found (while the server remembers
// the job), game scores, metrics plotted, a belief-choice game's tower belief, its pushes and
// samples, extractions, artifacts, plots and its rerun recording.

import { api, API } from "../api.js";
import { h, fill, pill, facts, num, when, duration, table, card, errorBox } from "../dom.js";
import { CONCEPT_COLOURS, lineChart } from "../charts.js";
import { selected } from "./runs.js";
import { towerBeliefsView } from "../tower_belief.js";

const SAMPLE_PAGE = 2000;
const RECORDING_PATH = "/api/v1/runs/{run_id}/recording.rrd";
const REPLAY_PATH = "/api/v1/runs/{run_id}/replay";
const ARTIFACT_FILE_PATH = "/api/v1/runs/{run_id}/artifacts/{artifact_id}";
const TOWER_BELIEFS_PATH = "/api/v1/runs/{run_id}/tower-beliefs";
/** What each figure artifact shows, as its caption (a training's Fig. 3; an evaluation's figures). */
const FIGURE_NAMES = {
  "figure/fig3": "The concepts as clusters of the training samples (Fig. 3)",
  "evaluation/fig3": "The concepts as clusters (Fig. 3)",
  "evaluation/fig4a": "Friction cone (Fig. 4A)",
  "evaluation/fig4b": "Resistance against height (Fig. 4B)",
  "evaluation/fig5": "Belief along a stuck and an easy push (Fig. 5)",
};

/** Nested parameters as dotted keys: [["config.push.speed", 0.08], ...]; scalar arrays stay whole. */
export function flatten(obj, prefix = "") {
  const out = [];
  for (const [key, value] of Object.entries(obj ?? {})) {
    const name = prefix ? `${prefix}.${key}` : key;
    if (value && typeof value === "object" && !Array.isArray(value) && Object.keys(value).length) {
      out.push(...flatten(value, name));
    } else {
      out.push([name, value]);
    }
  }
  return out;
}

export function show(value) {
  if (value === null || value === undefined) return "—";
  if (typeof value === "number") return num(value, 6);
  if (typeof value === "object") return JSON.stringify(value);
  return String(value);
}

/** Per-tower game scores from a run's extractions: blocks extracted and placed on top. */
export function scoresOf(extractions) {
  const byTower = new Map();
  for (const e of extractions) {
    byTower.set(e.tower_id, (byTower.get(e.tower_id) ?? 0) + (e.end === "placed" ? 1 : 0));
  }
  return [...byTower.entries()].sort((a, b) => a[0] - b[0]);
}

/** The metric keys a run of `kind` writes (the API lists none; these are the library's). */
export function knownMetrics(kind, concepts, methods = EVALUATION_METHODS) {
  if (kind === "training") return ["elbo", ...concepts.map((c) => `samples/${c}`)];
  if (kind === "evaluation") return [...methods.map((m) => `score/${m}`), "expected_max"];
  return [];
}

/** The methods an evaluation compares (the API's EvaluationCreate lists them). */
export const EVALUATION_METHODS = ["hma", "mixture", "feedforward", "ppo", "belief"];

export function evaluationMethods(schemas) {
  return schemas.field("EvaluationCreate", "methods").items?.enum ?? EVALUATION_METHODS;
}

/** The learning curve of an evaluation run: score/<method> against the sample budget (log
 * scale), one line a method, and the expected maximum dashed. `histories`: {key: points}. */
export function learningCurve(histories, methods, testid = "learning-curve") {
  const series = methods
    .map((m) => ({ name: m, points: (histories[`score/${m}`] ?? []).map((p) => [p.step, p.value]) }))
    .filter((s) => s.points.length);
  const xs = series.flatMap((s) => s.points.map((p) => p[0]));
  const top = histories.expected_max?.at(-1)?.value;
  if (top !== undefined && xs.length) {
    series.push({ name: "expected max", points: [[Math.min(...xs), top], [Math.max(...xs), top]], colour: "#64748b" });
  }
  if (!series.length) return null;
  return lineChart(series, {
    xLabel: "training samples",
    yLabel: "blocks placed (mean)",
    testid,
    logX: true,
    dashed: ["expected max"],
    height: 300,
  });
}

/** The paper's Table 1 (tries and successes of push, extract, place; all / side / middle blocks). */
function table1View(t) {
  const groups = Object.keys(t);
  const steps = ["push", "extract", "place"];
  const cell = (g, step) => {
    const tries = t[g][`${step}_tries`];
    const ok = t[g][`${step}_successes`];
    return tries ? `${ok} / ${tries} (${Math.round((100 * ok) / tries)}%)` : "—";
  };
  return [
    h("h3", {}, "Successes / tries"),
    table(
      [["Blocks", (g) => g], ...steps.map((step) => [step, (g) => cell(g, step)])],
      groups,
      { testid: "run-table1" },
    ),
  ];
}

export function render(root, route, lab) {
  const rid = Number(route.params[0]);
  const head = h("div", { class: "page-head", testid: "run-page" }, h("h1", {}, `Run #${rid}`));
  const body = h("div", {}, h("p", { class: "muted" }, "loading…"));
  root.append(head, body);
  let stopped = false;

  api(`/runs/${rid}`)
    .then((run) => {
      if (!stopped) draw(run);
    })
    .catch((err) => fill(body, errorBox(err.message, "run-error"), h("p", {}, h("a", { href: "#/runs" }, "all runs"))));

  function draw(run) {
    const compareBtn = h(
      "button",
      {
        type: "button",
        testid: "run-add-compare",
        onclick: () => {
          selected.add(run.id);
          compareBtn.textContent = `in comparison (${selected.size})`;
        },
      },
      selected.has(run.id) ? `in comparison (${selected.size})` : "Add to comparison",
    );
    const deleteMsg = h("div", {});
    let armed = null;
    const deleteBtn = h("button", { type: "button", class: "danger", testid: "run-delete" }, "Delete run");
    deleteBtn.addEventListener("click", async () => {
      if (!armed) {
        deleteBtn.textContent = "Click again to delete";
        armed = setTimeout(() => {
          armed = null;
          deleteBtn.textContent = "Delete run";
        }, 4000);
        return;
      }
      clearTimeout(armed);
      const remove = async (force) => {
        await api(`/runs/${run.id}`, { method: "DELETE", query: force ? { force: "true" } : undefined });
        selected.delete(run.id);
        lab.navigate("/runs");
      };
      try {
        await remove(false);
      } catch (err) {
        armed = null;
        deleteBtn.textContent = "Delete run";
        // other runs use it: say which, and ask before deleting it anyway
        const anyway =
          err.status === 409 && err.message.includes("used by")
            ? h("button", { type: "button", class: "danger", testid: "run-delete-force", onclick: () => remove(true).catch((e) => fill(deleteMsg, errorBox(e.message))) }, "Delete it anyway")
            : null;
        fill(deleteMsg, errorBox(err.message, "run-delete-error"), anyway);
      }
    });
    fill(
      head,
      h("h1", {}, `Run #${run.id} · ${run.kind} `, pill(run.status, "run-status")),
      h("div", { class: "buttons" }, compareBtn, deleteBtn),
    );

    const jobSlot = h("div", { testid: "run-job" });
    const scoresSlot = h("div", { testid: "run-scores" });
    const metricsSlot = h("div", { testid: "run-metrics" }, h("p", { class: "muted" }, "loading…"));
    const samplesSlot = h("div", { testid: "run-samples" }, h("p", { class: "muted" }, "loading…"));
    const extractionsSlot = h("div", { testid: "run-extractions" }, h("p", { class: "muted" }, "loading…"));
    const artifactsSlot = h("div", { testid: "run-artifacts" }, h("p", { class: "muted" }, "loading…"));
    const recordingSlot = h("div", { testid: "run-recording" });
    const params = flatten(run.params);

    // explorations and games push blocks on a session; trainings and evaluations do not
    const pushing = run.kind === "exploration" || run.kind === "game";
    const nextSlot = h("div", { testid: "run-next" });
    const beliefsSlot = h("div", { testid: "run-beliefs" });
    // shown once the run turns out to have a tower belief (games that chose their blocks by one)
    const towerSlot = h("div", { testid: "run-tower-beliefs" });
    const towerCard = card("Belief over the tower: P(loose) of each block", { testid: "run-tower-beliefs-card", hidden: true }, towerSlot);
    fill(
      body,
      deleteMsg,
      card("Next", { testid: "run-next-card" }, nextSlot),
      h(
        "div",
        { class: "grid-2" },
        card(
          "Run",
          {},
          facts(
            [
              ["Experiment", run.experiment],
              ["Kind", run.kind],
              ["Status", pill(run.status)],
              ...(pushing ? [["Session", run.session]] : []),
              ["Seed", run.seed ?? "—"],
              ["Code", run.code_version],
              ["Created", when(run.created_at)],
              ["Started", when(run.started_at)],
              ["Ended", when(run.ended_at)],
              ["Took", run.started_at ? duration(run.started_at, run.ended_at) : "—"],
            ],
            "run-facts",
          ),
          run.error ? errorBox(run.error, "run-error-message") : null,
          recordingSlot,
        ),
        card("What it found", {}, jobSlot, scoresSlot),
      ),
      card("Metrics", {}, metricsSlot),
      run.kind === "game" ? towerCard : null,
      run.kind === "game" ? card("Belief over concepts along each push (Fig. 5)", {}, beliefsSlot) : null,
      pushing ? card("Pushes and samples", {}, samplesSlot) : null,
      pushing
        ? h("div", { class: "grid-2" }, card("Extractions", {}, extractionsSlot), card("Artifacts", {}, artifactsSlot))
        : card("Artifacts", {}, artifactsSlot),
      card(
        `Parameters (${params.length})`,
        {},
        h(
          "details",
          { open: params.length <= 40 },
          h("summary", {}, "show all"),
          table(
            [
              ["Parameter", ([k]) => h("code", {}, k)],
              ["Value", ([, v]) => show(v)],
            ],
            params,
            { testid: "run-params", empty: "no parameters" },
          ),
        ),
      ),
    );

    drawNext(run, nextSlot);
    if (run.kind === "game") drawBeliefs(run, beliefsSlot);
    if (run.kind === "game" && lab.schemas.has(TOWER_BELIEFS_PATH)) drawTowerBeliefs(run, towerCard, towerSlot);
    drawJob(run, jobSlot);
    drawMetrics(run, metricsSlot);
    if (pushing) {
      drawSamples(run, samplesSlot);
      drawExtractions(run, extractionsSlot, scoresSlot);
    }
    drawArtifacts(run, artifactsSlot, recordingSlot);
  }

  /** What to do next with this run, and the runs it came from and that used it. */
  async function drawNext(run, slot) {
    const items = [];
    const done = run.status === "finished";
    if (run.kind === "exploration" && done) {
      items.push(h("a", { class: "button primary", href: `#/jobs?train=${run.id}`, testid: "next-train" }, "Train on this run"));
    }
    if (run.kind === "training" && done) {
      items.push(h("button", { type: "button", class: "primary", testid: "next-play", onclick: () => playWith(run.id) }, "Play with this model"));
    }
    const from = [];
    if (run.params.model_run) from.push(run.params.model_run);
    if (Array.isArray(run.params.exploration_runs)) from.push(...run.params.exploration_runs);
    if (run.params.evaluation_run) from.push(run.params.evaluation_run);
    if (run.params.pool_run) from.push(run.params.pool_run);
    if (from.length) {
      items.push(
        h("span", { class: "small", testid: "next-from" }, "from ", from.map((id, k) => [k ? ", " : "", h("a", { href: `#/runs/${id}`, testid: `next-from-${id}` }, `run ${id}`)])),
      );
    }
    const users = await api(`/runs/${run.id}/dependents`).catch(() => []);
    if (users.length) {
      const shown = users.slice(0, 20);
      items.push(
        h(
          "span",
          { class: "small", testid: "next-used-by" },
          "used by ",
          shown.map((u, k) => [k ? ", " : "", h("a", { href: `#/runs/${u.id}`, testid: `next-user-${u.id}` }, `run ${u.id} (${u.kind})`)]),
          users.length > shown.length ? ` and ${users.length - shown.length} more` : "",
        ),
      );
    }
    fill(slot, items.length ? h("div", { class: "buttons wrap" }, items) : h("p", { class: "muted small" }, "nothing leads on from this run yet"));
  }

  /** A sim session to play model `runId` on (the first open one, else a new one), its games form filled. */
  async function playWith(runId) {
    try {
      const sessions = await api("/sessions");
      let sid = sessions.find((x) => x.kind === "sim")?.id;
      if (sid === undefined) sid = (await api("/sessions", { method: "POST", body: { kind: "sim" } })).id;
      lab.navigate(`/sessions/${sid}?model=${runId}`);
    } catch (err) {
      fill(deleteMsg, errorBox(err.message));
    }
  }

  /** The belief over concepts after each step of every push of a game run (the paper's Fig. 5). */
  async function drawBeliefs(run, slot) {
    try {
      const pushes = await api(`/runs/${run.id}/beliefs`);
      if (!pushes.length) {
        fill(slot, h("p", { class: "muted small" }, "this run recorded no beliefs"));
        return;
      }
      const chooser = h(
        "select",
        { testid: "beliefs-push", onchange: (e) => showPush(pushes[Number(e.target.value)]) },
        pushes.map((p, i) => h("option", { value: String(i) }, `push ${i + 1}: layer ${p.layer}, position ${p.position} (${p.end})`)),
      );
      const chart = h("div", {});
      const showPush = (p) =>
        fill(
          chart,
          lineChart(
            p.concepts.map((name, k) => ({ name, points: p.steps.map((step, i) => [step, p.probabilities[i][k]]), colour: CONCEPT_COLOURS[k % CONCEPT_COLOURS.length] })),
            { xLabel: "step (1 mm)", yLabel: "P(concept)", height: 240, testid: "beliefs-chart", title: `push ${p.push_id}: ${p.end}` },
          ),
        );
      fill(slot, h("p", { class: "small muted" }, `${pushes.length} pushes with beliefs`), h("label", { class: "field inline" }, h("span", { class: "label" }, "Push"), chooser), chart);
      showPush(pushes[0]);
    } catch (err) {
      fill(slot, errorBox(err.message));
    }
  }

  /** A game's belief over each tower after every push, when it chose its blocks by one. */
  async function drawTowerBeliefs(run, cardEl, slot) {
    try {
      const view = towerBeliefsView(await api(`/runs/${run.id}/tower-beliefs`));
      if (stopped || !view) return;
      fill(slot, view);
      cardEl.hidden = false;
    } catch (err) {
      fill(slot, errorBox(err.message));
      cardEl.hidden = false;
    }
  }

  async function drawJob(run, slot) {
    // the result is the run's own, from the trial database: it outlasts the job and the lab
    try {
      const job = (await api("/jobs")).find((j) => j.run_id === run.id);
      const result = run.result || (job && job.result);
      if (!result) {
        const why = job ? `job ${job.id}: ${job.status}` : `${run.status}: no result recorded`;
        fill(slot, h("p", { class: "muted small" }, why));
        return;
      }
      const { table1, consistency, ...rest } = result;
      const rows = flatten(rest);
      const where = job ? `job ${job.id} (${job.kind}), ${job.status}` : `recorded with run ${run.id}, ${run.status}`;
      fill(
        slot,
        h("p", { class: "small muted" }, where),
        table(
          [
            ["Result", ([k]) => h("code", {}, k)],
            ["Value", ([, v]) => show(v)],
          ],
          rows,
          { testid: "run-result" },
        ),
        table1 ? table1View(table1) : null,
        consistency
          ? h("details", {}, h("summary", {}, "concept consistency"), h("pre", { class: "small" }, JSON.stringify(consistency, null, 1)))
          : null,
      );
    } catch (err) {
      fill(slot, errorBox(err.message));
    }
  }

  async function drawMetrics(run, slot) {
    const methods = evaluationMethods(lab.schemas);
    let keys = knownMetrics(run.kind, lab.info.concepts, methods);
    if (!keys.length) {
      // other kinds: whatever the run logged (GET /runs/{id}/metrics lists the keys)
      keys = await api(`/runs/${run.id}/metrics`).catch(() => []);
    }
    const chartSlot = h("div", {});
    const countsSlot = h("div", {});
    const keyInput = h("input", { type: "text", testid: "metric-key", placeholder: "metric key, e.g. elbo", value: keys[0] ?? "" });
    const plotOne = async (key) => {
      try {
        const m = await api(`/runs/${run.id}/metrics/${encodeURIComponent(key).replaceAll("%2F", "/")}`);
        if (!m.points.length) {
          fill(chartSlot, h("p", { class: "muted", testid: "metric-empty" }, `no "${key}" recorded for this run`));
          return;
        }
        fill(
          chartSlot,
          lineChart([{ name: key, points: m.points.map((p) => [p.step, p.value]) }], {
            xLabel: "step",
            yLabel: key,
            testid: "metric-chart",
          }),
        );
      } catch (err) {
        fill(chartSlot, errorBox(err.message));
      }
    };
    fill(
      slot,
      h(
        "form",
        {
          class: "inline",
          onsubmit: (e) => {
            e.preventDefault();
            if (keyInput.value.trim()) plotOne(keyInput.value.trim());
          },
        },
        h("label", { class: "field inline wide" }, h("span", { class: "label" }, "Metric"), keyInput),
        h("button", { type: "submit" }, "Plot"),
      ),
      chartSlot,
      countsSlot,
    );
    if (!keys.length) {
      fill(chartSlot, h("p", { class: "muted" }, `${/^[aeiou]/.test(run.kind) ? "an" : "a"} ${run.kind} run records no metric by default: type a key to plot one`));
      return;
    }
    if (run.kind === "evaluation") {
      const histories = {};
      await Promise.all(
        keys.map((k) =>
          api(`/runs/${run.id}/metrics/${k}`)
            .then((m) => {
              histories[k] = m.points;
            })
            .catch(() => {}),
        ),
      );
      if (stopped) return;
      const chart = learningCurve(histories, methods);
      fill(chartSlot, chart ?? h("p", { class: "muted" }, "no learning-curve point recorded yet"));
      return;
    }
    plotOne(keys[0]);
    const counts = keys.filter((k) => k.startsWith("samples/"));
    if (counts.length) {
      const values = await Promise.all(
        counts.map((k) =>
          api(`/runs/${run.id}/metrics/${k}`)
            .then((m) => m.points.at(-1)?.value ?? null)
            .catch(() => null),
        ),
      );
      if (values.some((v) => v !== null)) {
        fill(
          countsSlot,
          h("h3", {}, "Training samples by concept"),
          table(
            [
              ["Concept", (i) => counts[i].slice("samples/".length)],
              ["Samples", (i) => num(values[i])],
            ],
            counts.map((_, i) => i),
            { testid: "run-concept-counts" },
          ),
        );
      }
    }
  }

  async function drawSamples(run, slot, offset = 0) {
    try {
      const page = await api(`/runs/${run.id}/samples`, { query: { offset, limit: SAMPLE_PAGE } });
      if (stopped) return;
      const n = page.step.length;
      if (!n && !offset) {
        fill(slot, h("p", { class: "muted", testid: "run-samples-empty" }, "this run recorded no samples"));
        return;
      }
      const fx = page.state_fields.indexOf("f_x");
      const fy = page.state_fields.indexOf("f_y");
      const qx = page.state_fields.indexOf("q_x");
      const pushes = new Map();
      for (let i = 0; i < n; i++) {
        const id = page.push_id[i];
        let p = pushes.get(id);
        if (!p) {
          p = { id, rows: [], t0: page.time[i], t1: page.time[i], fmax: 0, qmax: 0 };
          pushes.set(id, p);
        }
        const s = page.state[i];
        p.rows.push(i);
        p.t1 = page.time[i];
        p.fmax = Math.max(p.fmax, Math.hypot(s[fx], s[fy]));
        p.qmax = Math.max(p.qmax, Math.abs(s[qx]));
      }
      const list = [...pushes.values()];
      const chartSlot = h("div", {});
      const showPush = (p) => {
        const pts = (col, scale = 1) => p.rows.map((i) => [page.step[i], scale * page.state[i][col]]);
        fill(
          chartSlot,
          h(
            "div",
            { class: "grid-2" },
            lineChart(
              [
                { name: "f_x (N)", points: pts(fx) },
                { name: "f_y (N)", points: pts(fy) },
              ],
              { xLabel: "step", yLabel: "N", height: 220, title: `push ${p.id}: force`, testid: "push-force-chart", sync: "push", width: 460 },
            ),
            lineChart([{ name: "q_x (mm)", points: pts(qx, 1000), colour: "#16a34a" }], {
              xLabel: "step",
              yLabel: "mm",
              height: 220,
              title: `push ${p.id}: block displacement`,
              testid: "push-displacement-chart",
              sync: "push",
              width: 460,
            }),
          ),
        );
      };
      const more = n === SAMPLE_PAGE;
      fill(
        slot,
        h(
          "p",
          { testid: "run-samples-summary" },
          `samples ${offset + 1}–${offset + n}${more ? " (more on the next page)" : ""}: ${list.length} push${list.length === 1 ? "" : "es"}`,
          " ",
          offset
            ? h("button", { type: "button", class: "link", onclick: () => drawSamples(run, slot, Math.max(0, offset - SAMPLE_PAGE)) }, "‹ earlier")
            : null,
          more ? h("button", { type: "button", class: "link", onclick: () => drawSamples(run, slot, offset + SAMPLE_PAGE) }, "later ›") : null,
        ),
        table(
          [
            ["Push", (p) => p.id],
            ["Samples", (p) => p.rows.length],
            ["Time (s)", (p) => `${num(p.t0, 4)} – ${num(p.t1, 4)}`],
            ["Peak |f| (N)", (p) => num(p.fmax, 3)],
            ["Peak |q_x| (mm)", (p) => num(1000 * p.qmax, 3)],
            ["", (p) => h("button", { type: "button", class: "link", onclick: () => showPush(p) }, "plot")],
          ],
          list,
          { testid: "run-pushes" },
        ),
        chartSlot,
      );
      if (list.length) showPush(list[0]);
    } catch (err) {
      fill(slot, errorBox(err.message));
    }
  }

  async function drawExtractions(run, slot, scoresSlot) {
    try {
      const ex = await api(`/runs/${run.id}/extractions`);
      if (stopped) return;
      fill(
        slot,
        table(
          [
            ["Tower", (e) => e.tower_id],
            ["Block", (e) => `layer ${e.layer}, pos ${e.position}`],
            ["End", (e) => pill(e.end)],
            ["Slot", (e) => (e.slot ? `layer ${e.slot[0]}, pos ${e.slot[1]}` : "—")],
            ["Perturbation (mm)", (e) => num(1000 * e.perturbation, 3)],
            ["Placement error (mm)", (e) => (e.placement_error === null ? "—" : num(1000 * e.placement_error, 3))],
          ],
          ex,
          { testid: "run-extractions-table", empty: "no extraction" },
        ),
      );
      if (run.kind === "game" && ex.length) {
        const scores = scoresOf(ex);
        const mean = scores.reduce((a, [, s]) => a + s, 0) / scores.length;
        scoresSlot.append(
          h("h3", {}, "Game scores (blocks placed)"),
          h("p", { testid: "run-score-mean" }, `mean ${num(mean, 3)} over ${scores.length} tower${scores.length === 1 ? "" : "s"}`),
          table(
            [
              ["Tower", ([t]) => t],
              ["Score", ([, s]) => s],
            ],
            scores,
            { testid: "run-scores-table" },
          ),
        );
      }
    } catch (err) {
      fill(slot, errorBox(err.message));
    }
  }

  async function drawArtifacts(run, slot, recordingSlot) {
    try {
      const arts = await api(`/runs/${run.id}/artifacts`);
      if (stopped) return;
      const canFetch = lab.schemas.has(ARTIFACT_FILE_PATH);
      const fileUrl = (a) => `${API}/runs/${run.id}/artifacts/${a.id}`;
      const plots = arts.filter((a) => (a.media_type || "").startsWith("image/"));
      fill(
        slot,
        table(
          [
            ["Kind", (a) => (canFetch ? h("a", { href: fileUrl(a) }, a.kind) : a.kind)],
            ["SHA-256", (a) => h("code", { title: a.sha256 }, a.sha256.slice(0, 12))],
            ["Trained on / from", (a) => show(a.trained_on)],
            ["Created", (a) => when(a.created_at)],
          ],
          arts,
          { testid: "run-artifacts-table", empty: "no artifact" },
        ),
        plots.length
          ? h(
              "div",
              { class: "plots", testid: "run-plots" },
              h("h3", {}, "Plots"),
              canFetch
                ? plots.map((a) =>
                    h("figure", { testid: `plot-${a.kind}` }, h("img", { src: fileUrl(a), alt: a.kind }), h("figcaption", {}, FIGURE_NAMES[a.kind] ?? a.kind)),
                  )
                : h("p", { class: "muted" }, `${plots.length} plot(s) recorded; the API serves no artifact file yet`),
            )
          : null,
      );
      const recorded = arts.some((a) => a.kind === "rerun/recording");
      drawRecording(run, recordingSlot, recorded);
    } catch (err) {
      fill(slot, errorBox(err.message));
    }
  }

  async function drawRecording(run, slot, recorded) {
    const viewerSlot = h("div", { testid: "run-replay-viewer" });
    const present = (rrdUrl, viewerUrl) =>
      fill(
        slot,
        h(
          "p",
          { class: "recording" },
          "Recording: ",
          h("a", { href: rrdUrl, download: `run-${run.id}.rrd`, testid: "run-rrd-link" }, `run-${run.id}.rrd`),
          viewerUrl
            ? [
                " · ",
                h("a", { href: viewerUrl, target: "_blank", rel: "noopener", testid: "run-replay-link" }, "replay in the rerun viewer ↗"),
                " · ",
                h(
                  "button",
                  {
                    type: "button",
                    class: "link",
                    testid: "run-replay-here",
                    onclick: () =>
                      fill(
                        viewerSlot,
                        h("div", { class: "viewer" }, h("iframe", { src: viewerUrl, title: `rerun: run ${run.id}`, testid: "run-replay-frame" })),
                      ),
                  },
                  "replay here",
                ),
              ]
            : h("span", { class: "muted small" }, " (the rerun viewer is off: open the file with `rerun run-N.rrd`)"),
        ),
        viewerSlot,
      );
    if (!recorded) return;
    if (lab.schemas.has(REPLAY_PATH)) {
      try {
        const replay = await api(`/runs/${run.id}/replay`);
        if (!stopped) present(replay.rrd_url, replay.viewer_url);
      } catch (err) {
        if (!stopped) fill(slot, errorBox(err.message, "run-replay-error"));
      }
    } else if (lab.schemas.has(RECORDING_PATH)) {
      present(`${API}/runs/${run.id}/recording`, null);
    } else {
      fill(slot, h("p", { class: "muted small" }, "A rerun recording (.rrd) is saved on the server; this API version does not serve it."));
    }
  }

  return () => {
    stopped = true;
  };
}
