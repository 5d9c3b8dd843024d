// #/jobs: every job of this server (polled), the training form (needs no session), and the
// evaluation form (not in the API yet). Explorations and games start from a session's page.

import { api } from "../api.js";
import { h, fill, pill, duration, when, table, card, errorBox } from "../dom.js";
import { schemaForm } from "../forms.js";
import { progressFraction, progressWords } from "../progress.js";

const POLL_MS = 1500;
const TERMINAL = new Set(["finished", "failed", "cancelled", "interrupted"]);

function progressCell(j) {
  const p = j.progress;
  const words = TERMINAL.has(j.status) ? `${p.done} / ${p.total} ${p.unit}` : progressWords(p);
  return h(
    "div",
    { class: "progress small", dataset: { done: String(p.done), total: String(p.total) } },
    h("div", { class: "progress-bar", style: { width: `${(100 * progressFraction(p)).toFixed(1)}%` } }),
    h("span", { class: "progress-text" }, p.total ? words : "—"),
  );
}

export function render(root, route, lab) {
  const list = h("div", { testid: "jobs-list" }, h("p", { class: "muted" }, "loading…"));
  const started = h("div", { testid: "training-started" });
  const picker = h("div", { class: "picker", testid: "training-picker" }, h("p", { class: "muted small" }, "loading runs…"));
  const trainingForm = schemaForm(lab.schemas, "TrainingCreate", {
    testid: "training-form",
    submitLabel: "Start training",
    fields: [
      {
        name: "exploration_runs",
        label: "Exploration runs",
        placeholder: "all finished",
        hint: "run ids, comma separated (empty: all finished explorations)",
      },
      { name: "samples", label: "Samples", placeholder: "all" },
      { name: "seed", label: "Seed" },
      { name: "iterations", label: "ADVI iterations", placeholder: "10000" },
    ],
    onSubmit: async (body) => {
      const job = await api("/jobs/trainings", { method: "POST", body });
      fill(
        started,
        h("p", { class: "ok" }, `training job ${job.id} started: `, h("a", { href: `#/runs/${job.run_id}` }, `run ${job.run_id}`)),
      );
      refresh();
    },
  });
  const evaluationStarted = h("div", { testid: "evaluation-started" });
  const canEvaluate = lab.schemas.has("/api/v1/jobs/evaluations", "post");
  const evaluationForm = canEvaluate
    ? schemaForm(lab.schemas, "EvaluationCreate", {
        testid: "evaluation-form",
        submitLabel: "Start evaluation",
        fields: [
          { name: "preset", label: "Preset", hint: "ci: a few minutes; full: the paper's curve (hours)" },
          { name: "methods", label: "Methods", hint: "none ticked: every method" },
          { name: "attempts", label: "Attempts per point", placeholder: "the preset's" },
          { name: "seed", label: "Seed" },
          { name: "workers", label: "Worker processes" },
        ],
        onSubmit: async (body) => {
          const job = await api("/jobs/evaluations", { method: "POST", body });
          fill(
            evaluationStarted,
            h(
              "p",
              { class: "ok" },
              `evaluation job ${job.id} started: `,
              job.run_id ? h("a", { href: `#/runs/${job.run_id}` }, `run ${job.run_id}`) : "its run comes when it opens",
            ),
          );
          refresh();
        },
      })
    : schemaForm(lab.schemas, "EvaluationCreate", {
        testid: "evaluation-form",
        submitLabel: "Start evaluation",
        disabled: "comes with the learning-curve issue",
        fields: [
          { name: "preset", label: "Preset", hint: "" },
          { name: "attempts", label: "Attempts", hint: "" },
          { name: "seed", label: "Seed", hint: "" },
        ],
        onSubmit: async () => {},
      });

  root.append(
    h("h1", {}, "Jobs"),
    h(
      "p",
      { class: "lead" },
      "Explorations and games run on a session (start them from ",
      h("a", { href: "#/sessions" }, "its page"),
      "); training runs on stored explorations and needs no session.",
    ),
    h(
      "div",
      { class: "grid-2" },
      card("Train HMA", { testid: "training-card" }, trainingForm, started, h("h3", {}, "Pick explorations"), picker),
      card(
        "Evaluate (learning curve)",
        { testid: "evaluation-card" },
        h("p", { class: "muted small" }, "Every method against sample budgets, scored on the same unseen towers."),
        evaluationForm,
        evaluationStarted,
      ),
    ),
    card("All jobs", {}, list),
  );

  // the picker: recent finished explorations, ticking one adds its id to the form
  const runsInput = trainingForm.querySelector('[name="exploration_runs"]');
  // arriving from an exploration's "Train on this run": that run is the data
  const asked = route.query.get("train");
  if (asked && runsInput) runsInput.value = asked;
  api("/runs", { query: { kind: "exploration", status: "finished", limit: 30 } })
    .then((page) => {
      if (!page.runs.length) {
        fill(picker, h("p", { class: "muted small" }, "no finished exploration yet"));
        return;
      }
      fill(
        picker,
        page.runs.map((r) =>
          h(
            "label",
            { class: "check small" },
            h("input", {
              type: "checkbox",
              value: String(r.id),
              checked: asked ? asked.split(",").includes(String(r.id)) : false,
              onchange: (e) => {
                const ids = new Set(runsInput.value.split(/[\s,]+/).filter(Boolean));
                if (e.target.checked) ids.add(e.target.value);
                else ids.delete(e.target.value);
                runsInput.value = [...ids].join(", ");
              },
            }),
            ` run ${r.id} · ${when(r.created_at)} · ${r.params?.towers ?? "?"} tower${r.params?.towers === 1 ? "" : "s"}`,
          ),
        ),
      );
    })
    .catch((err) => fill(picker, errorBox(err.message)));

  let stopped = false;
  let timer = null;
  async function refresh() {
    try {
      const jobs = await api("/jobs");
      if (stopped) return;
      fill(
        list,
        table(
          [
            ["Job", (j) => `#${j.id}`],
            ["Kind", (j) => j.kind],
            ["Status", (j) => pill(j.status)],
            ["Session", (j) => (j.session_id ? h("a", { href: `#/sessions/${j.session_id}` }, `#${j.session_id}`) : "—")],
            ["Progress", progressCell],
            ["Run", (j) => (j.run_id ? h("a", { href: `#/runs/${j.run_id}` }, `run ${j.run_id}`) : "—")],
            ["Took", (j) => (j.started_at ? duration(j.started_at, j.ended_at) : "—")],
            [
              "",
              (j) =>
                TERMINAL.has(j.status)
                  ? j.status === "failed"
                    ? h("span", { class: "error small" }, j.error ?? "failed")
                    : h("span", { class: "muted small" }, j.status === "interrupted" ? "the lab stopped" : j.status === "cancelled" ? "cancelled" : "")
                  : h(
                      "button",
                      {
                        type: "button",
                        class: "danger small",
                        onclick: async () => {
                          try {
                            await api(`/jobs/${j.id}/cancel`, { method: "POST" });
                          } catch (err) {
                            // 409: it ended before the cancel reached it; the refresh shows how
                            if (err.status !== 409) fill(started, errorBox(err.message));
                          }
                          refresh();
                        },
                      },
                      "cancel",
                    ),
            ],
          ],
          jobs.slice().reverse(),
          { testid: "jobs-table", rowTestid: (j) => `job-row-${j.id}`, empty: "no job since the server started" },
        ),
      );
    } catch (err) {
      if (!stopped) fill(list, errorBox(err.message));
    }
    clearTimeout(timer); // a refresh after a submit and the polling one: keep one timer
    if (!stopped) timer = setTimeout(refresh, POLL_MS);
  }
  refresh();
  return () => {
    stopped = true;
    clearTimeout(timer);
  };
}
