// #/sessions/{id}: one session live. The viser 3D view and the rerun web viewer (embedded), the
// current job's progress and cancel, labelled belief bars and the push trace from the job's event
// stream, forms to start an exploration or games here, reset and close.

import { api } from "../api.js";
import { h, fill, pill, facts, num, when, duration, table, card, errorBox } from "../dom.js";
import { schemaForm } from "../forms.js";
import { BeliefBars, PushTrace } from "../charts.js";
import { JobStream } from "../live.js";
import { progressFraction, progressWords } from "../progress.js";

const POLL_MS = 1000;
const TERMINAL = new Set(["finished", "failed", "cancelled", "interrupted"]);

/** An embedded viewer (viser, rerun) with a hide/show switch: a hidden viewer's frame is
 * removed (no rendering, no connection), and the choice is remembered in this browser. */
function viewerFrame(name, url, title, testid, current = () => url) {
  if (!url) {
    return h(
      "div",
      { class: "viewer-off", testid: `${testid}-off` },
      h("strong", {}, `${name}: viewer off`),
      h("p", { class: "muted" }, "The server runs without live viewers (JENGA_VIEWERS=false)."),
    );
  }
  // hidden until asked for (a viewer renders in software on most lab machines); the choice is kept
  const key = `jenga.viewer.${name}.shown`;
  const slot = h("div", { class: "viewer-slot" });
  const toggle = h("button", { type: "button", class: "link small", testid: `${testid}-toggle` });
  const draw = () => {
    const shown = localStorage.getItem(key) === "1";
    toggle.textContent = shown ? `hide ${name}` : `show ${name}`;
    fill(
      slot,
      shown
        ? h("iframe", { src: current(), title, testid, allow: "fullscreen", referrerpolicy: "no-referrer" })
        : h(
            "div",
            { class: "viewer-off small", testid: `${testid}-hidden` },
            h("button", { type: "button", testid: `${testid}-show`, onclick: () => toggle.click() }, `show ${name}`),
            ` (${title}; hidden to save this machine's CPU)`,
          ),
    );
  };
  toggle.addEventListener("click", () => {
    if (localStorage.getItem(key) === "1") localStorage.removeItem(key);
    else localStorage.setItem(key, "1");
    draw();
  });
  draw();
  const el = h(
    "div",
    { class: "viewer" },
    slot,
    h(
      "div",
      { class: "viewer-links" },
      h("a", { href: url, target: "_blank", rel: "noopener", class: "small" }, `open ${name} in its own tab ↗`),
      toggle,
    ),
  );
  /** Draw the frame again if it shows another address than `current()` gives now. */
  el.refresh = () => {
    const frame = slot.querySelector("iframe");
    if (frame && frame.getAttribute("src") !== current()) draw();
  };
  return el;
}

export function render(root, route, lab) {
  const sid = Number(route.params[0]);
  const concepts = lab.info.concepts;
  let stopped = false;
  let timer = null;
  let stream = null;
  let job = null; // the JobOut followed now
  let drawPending = false;
  let viserUrl = null; // viser's address framing this session's tower, once the lab gives it

  // -- static frame ------------------------------------------------------------------------
  const statusSlot = h("span", {}, pill("…", "session-status"));
  const info = h("div", { testid: "session-info" });
  const message = h("div", { testid: "session-message" });
  const resetBtn = h("button", { type: "button", testid: "session-reset" }, "Reset tower");
  const closeBtn = h("button", { type: "button", class: "danger", testid: "session-close" }, "Close session");

  const jobTitle = h("span", { testid: "job-title" }, "no job yet");
  const jobStatus = h("span", {}, pill(null, "job-status"));
  const progressBar = h("div", { class: "progress-bar" });
  const progressText = h("span", { class: "progress-text" }, "");
  const progress = h("div", { class: "progress", testid: "job-progress", dataset: { done: "0", total: "0" } }, progressBar, progressText);
  const cancelBtn = h("button", { type: "button", class: "danger", testid: "job-cancel", disabled: true }, "Cancel job");
  const runLink = h("span", { testid: "job-run" });
  const jobError = h("div", { testid: "job-error" });
  const block = h("p", { class: "muted", testid: "pushed-block" }, "no push yet");
  let bars = new BeliefBars(concepts);
  const barsSlot = h("div", {}, bars.el);
  let trace = new PushTrace();
  const traceSlot = h("div", {}, trace.el);
  const jobsList = h("div", { testid: "session-jobs" });

  const exploreForm = schemaForm(lab.schemas, "ExplorationCreate", {
    testid: "explore-form",
    title: "Explore",
    submitLabel: "Start exploration",
    fixed: { session_id: sid },
    fields: [
      { name: "towers", label: "Towers" },
      { name: "seed", label: "Seed" },
      { name: "max_pushes", label: "Max pushes / tower", placeholder: "every playable block" },
    ],
    onSubmit: async (body) => follow(await api("/jobs/explorations", { method: "POST", body })),
  });
  const modelList = h("datalist", { id: "trained-models" }, h("option", { value: "shipped" }, "the shipped model"));
  const gamesForm = schemaForm(lab.schemas, "GamesCreate", {
    testid: "games-form",
    title: "Play games",
    submitLabel: "Start games",
    fixed: { session_id: sid },
    fields: [
      { name: "model", label: "Model", hint: "shipped, or a finished training run's id" },
      { name: "towers", label: "Towers" },
      { name: "seed", label: "Seed" },
      { name: "max_pushes", label: "Max pushes / tower", placeholder: "until the tower falls" },
      { name: "inference", label: "Inference" },
      { name: "choice", label: "Block choice", hint: "random (the paper's), or by the model's belief over the tower" },
      { name: "expected_max", label: "Probe the expected maximum first" },
    ],
    onSubmit: async (body) => follow(await api("/jobs/games", { method: "POST", body })),
  });
  gamesForm.querySelector('[name="model"]')?.setAttribute("list", "trained-models");
  // viser's camera frames this session's tower once the lab says where it stands
  const viserViewer = viewerFrame("viser", lab.info.viser_url, "viser: the live towers", "viser-frame", () => viserUrl ?? lab.info.viser_url);
  // arriving from a training run's "Play with this model": its id is the model to play
  const asked = route.query.get("model");
  const modelInput = gamesForm.querySelector('[name="model"]');
  if (asked && modelInput) {
    modelInput.value = asked;
    modelInput.dataset.from = "link";
  }

  root.append(
    h(
      "div",
      { class: "page-head", testid: "session-page" },
      h("h1", {}, `Session #${sid} `, statusSlot),
      h("div", { class: "buttons" }, resetBtn, closeBtn),
    ),
    message,
    info,
    h(
      "div",
      { class: "live-grid" },
      card(
        "Tower (viser)",
        { testid: "viser-card" },
        h("p", { class: "muted small" }, "Every live session's tower, side by side; the pushed block is highlighted; a game choosing by the tower belief colours each block by its P(loose), red stuck to green loose."),
        // viser's camera frames this session's tower once the lab says where it stands
        viserViewer,
      ),
      card(
        "Current job",
        { testid: "job-panel" },
        h("div", { class: "job-line" }, jobTitle, jobStatus, runLink),
        progress,
        h("div", { class: "buttons" }, cancelBtn),
        jobError,
        h("h3", {}, "Belief over concepts"),
        block,
        barsSlot,
      ),
      card(
        "Traces (rerun)",
        { testid: "rerun-card" },
        h("p", { class: "muted small" }, "Force, displacement, perturbation and beliefs of the current run."),
        viewerFrame("rerun", lab.info.rerun_url, "rerun: the run's traces", "rerun-frame"),
      ),
      card("Push trace", { testid: "trace-card" }, traceSlot),
    ),
    card("Start a job on this session", { testid: "job-forms" }, h("div", { class: "grid-2" }, exploreForm, gamesForm), modelList),
    card("Jobs on this session", {}, jobsList),
  );

  // -- the followed job ---------------------------------------------------------------------
  function showJob(j) {
    job = j;
    fill(jobTitle, `${j.kind} · job ${j.id}`);
    fill(jobStatus, pill(j.status, "job-status"));
    fill(runLink, j.run_id ? h("a", { href: `#/runs/${j.run_id}`, testid: "job-run-link" }, `run ${j.run_id}`) : "");
    showProgress(j.progress);
    cancelBtn.disabled = TERMINAL.has(j.status);
    // a user's cancel, or the lab stopping, is said as what it is, not shown as an error
    const ended = j.status === "cancelled" ? "cancelled" : j.status === "interrupted" ? "interrupted: the lab stopped" : null;
    fill(
      jobError,
      ended ? h("p", { class: "muted small", testid: "job-ended-note" }, ended) : j.error ? errorBox(j.error, "job-error-message") : "",
    );
  }

  function showProgress(p) {
    progressBar.style.width = `${(100 * progressFraction(p)).toFixed(1)}%`;
    progress.dataset.done = String(p.done);
    progress.dataset.total = String(p.total);
    progress.dataset.phase = p.phase || "";
    progressText.textContent = progressWords(p);
  }

  function scheduleDraw() {
    if (drawPending) return;
    drawPending = true;
    requestAnimationFrame(() => {
      drawPending = false;
      if (!stopped) trace.draw();
    });
  }

  function follow(j) {
    if (stream) stream.close();
    bars = new BeliefBars(concepts);
    fill(barsSlot, bars.el);
    trace = new PushTrace();
    fill(traceSlot, trace.el);
    fill(block, "no push yet");
    showJob(j);
    refreshJobs();
    stream = new JobStream(j.id, {
      status: (data) => showJob(data),
      progress: (p) => {
        if (job) job.progress = p;
        showProgress(p);
      },
      tower: (t) => fill(block, `new tower (seed ${t.seed}, ${t.layers} layers)`),
      sample: (s) => {
        const [layer, position] = s.block;
        block.textContent = `pushing block layer ${layer}, position ${position} · push ${s.push}, step ${s.step}`;
        bars.update(s.belief);
        trace.add(s);
        scheduleDraw();
      },
      cancelling: () => {
        cancelBtn.disabled = true;
        fill(jobStatus, pill("cancelling", "job-status"));
      },
      end: (data) => {
        showJob(data);
        trace.draw();
        refreshJobs();
        refreshSession();
      },
      error: (msg) => fill(jobError, errorBox(msg)),
    });
  }

  // -- the session ----------------------------------------------------------------------------
  function showSession(s) {
    if (s.viser_url && s.viser_url !== viserUrl) {
      viserUrl = s.viser_url;
      viserViewer.refresh?.();
    }
    fill(statusSlot, pill(s.status, "session-status"));
    fill(
      info,
      facts(
        [
          ["Kind", s.kind],
          ["Seed", s.seed],
          ["Tower", s.tower ? `${s.tower.layers} layers, ${s.tower.blocks} blocks (seed ${s.tower.seed})` : "building…"],
          ["Simulated", s.tower ? `${num(s.tower.sim_time, 4)} s` : "—"],
          ["Created", when(s.created_at)],
          ["Job", s.job_id ? `job ${s.job_id}` : "none"],
        ],
        "session-facts",
      ),
      s.error ? errorBox(s.error, "session-error") : null,
    );
    resetBtn.disabled = s.status !== "idle";
    if (s.job_id && (!job || job.id !== s.job_id)) {
      api(`/jobs/${s.job_id}`)
        .then((j) => !stopped && (!job || job.id !== j.id) && follow(j))
        .catch(() => {});
    }
  }

  async function refreshSession() {
    try {
      const s = await api(`/sessions/${sid}`);
      if (stopped) return false;
      showSession(s);
      return s.status !== "closed";
    } catch (err) {
      if (stopped) return false;
      const back = h("p", {}, h("a", { href: "#/sessions" }, "back to the sessions"));
      if (err.status === 404) {
        // no such session: a not-found page, not a session page with empty panels
        fill(root, h("h1", {}, "Session not found"), errorBox(err.message, "session-error"), back);
        return false;
      }
      fill(message, errorBox(err.message, "session-error"), back);
      return true;
    }
  }

  async function refreshJobs() {
    try {
      const jobs = await api("/jobs", { query: { session_id: sid } });
      if (stopped) return;
      fill(
        jobsList,
        table(
          [
            ["Job", (j) => `#${j.id}`],
            ["Kind", (j) => j.kind],
            ["Status", (j) => pill(j.status)],
            ["Progress", (j) => (j.progress.total ? `${j.progress.done} / ${j.progress.total} ${j.progress.unit}` : "—")],
            ["Run", (j) => (j.run_id ? h("a", { href: `#/runs/${j.run_id}` }, `run ${j.run_id}`) : "—")],
            ["Took", (j) => (j.started_at ? duration(j.started_at, j.ended_at) : "—")],
            ["Follow", (j) => h("button", { type: "button", class: "link", onclick: () => follow(j) }, "show")],
          ],
          jobs.slice().reverse(),
          { testid: "session-jobs-table", empty: "no job yet" },
        ),
      );
      if (!job && jobs.length) follow(jobs[jobs.length - 1]);
    } catch (err) {
      if (!stopped) fill(jobsList, errorBox(err.message));
    }
  }

  const poll = async () => {
    const alive = await refreshSession();
    if (!stopped && alive) timer = setTimeout(poll, POLL_MS);
  };

  cancelBtn.addEventListener("click", async () => {
    if (!job) return;
    cancelBtn.disabled = true;
    const asked = job;
    try {
      await api(`/jobs/${asked.id}/cancel`, { method: "POST" });
      // the stream may already have ended the job: its answer is older than that, keep the stream's
      if (job === asked && !TERMINAL.has(job.status)) fill(jobStatus, pill("cancelling", "job-status"));
    } catch (err) {
      // 409: the job ended before the cancel reached it; its stream says how
      if (err.status !== 409) fill(jobError, errorBox(err.message));
    }
  });
  resetBtn.addEventListener("click", async () => {
    fill(message);
    try {
      showSession(await api(`/sessions/${sid}/reset`, { method: "POST" }));
    } catch (err) {
      fill(message, errorBox(err.message, "session-error"));
    }
  });
  let armed = null;
  closeBtn.addEventListener("click", async () => {
    if (!armed) {
      closeBtn.textContent = "Click again to close";
      armed = setTimeout(() => {
        armed = null;
        closeBtn.textContent = "Close session";
      }, 4000);
      return;
    }
    clearTimeout(armed);
    armed = null;
    try {
      await api(`/sessions/${sid}`, { method: "DELETE" });
      lab.navigate("/sessions");
    } catch (err) {
      fill(message, errorBox(err.message, "session-error"));
    }
  });

  api("/runs", { query: { kind: "training", status: "finished", limit: 20 } })
    .then((page) => {
      for (const r of page.runs) modelList.append(h("option", { value: String(r.id) }, `training run ${r.id}`));
    })
    .catch(() => {});
  poll();
  refreshJobs();

  return () => {
    stopped = true;
    clearTimeout(timer);
    clearTimeout(armed);
    if (stream) stream.close();
  };
}
