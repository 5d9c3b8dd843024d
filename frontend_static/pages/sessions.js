// #/sessions, the first page: what to do first, the open sessions (polled), the form that creates
// a sim or robot session, and the latest runs.

import { api } from "../api.js";
import { h, fill, pill, when, table, card, errorBox } from "../dom.js";
import { schemaForm } from "../forms.js";

const POLL_MS = 1500;

export function render(root, _route, lab) {
  const list = h("div", { testid: "sessions-list" }, h("p", { class: "muted" }, "loading…"));
  const latest = h("div", { testid: "latest-runs-slot" }, h("p", { class: "muted" }, "loading…"));
  const form = schemaForm(lab.schemas, "SessionCreate", {
    testid: "session-form",
    submitLabel: "Create session",
    fields: [
      { name: "kind", label: "Kind", hint: "sim: ground truth; robot: plays through the robot driver, sees through its camera and feels a filtered force" },
      { name: "seed", label: "Tower seed" },
    ],
    onSubmit: async (body) => {
      const session = await api("/sessions", { method: "POST", body });
      lab.navigate(`/sessions/${session.id}`);
    },
  });
  root.append(
    h("h1", {}, "Sessions"),
    h(
      "p",
      { class: "lead" },
      "A session owns one tower (simulated, or a robot rig, by default the emulated one: its games send motions, see through the camera and feel a filtered force) and runs one job at a time.",
    ),
    card(
      "Getting started",
      { testid: "getting-started" },
      h(
        "ol",
        { class: "steps" },
        h("li", {}, h("b", {}, "Create a session"), " below: a simulated tower (or the robot rig)."),
        h("li", {}, h("b", {}, "Explore"), ": on the session's page, start an exploration; the robot pushes blocks at random and records what it feels."),
        h("li", {}, h("b", {}, "Train"), ": on the exploration's run page, ", h("i", {}, "Train on this run"), " learns the concepts and the Bayesian network."),
        h("li", {}, h("b", {}, "Play"), ": on the training's run page, ", h("i", {}, "Play with this model"), " plays games on a session with it."),
      ),
      h("p", { class: "small muted" }, "Every run is kept: compare them on ", h("a", { href: "#/runs" }, "Runs"), ". The learning curve the lab ships is an evaluation run there."),
    ),
    h("div", { class: "grid-2" }, card("New session", { testid: "session-create" }, form), card("Open sessions", {}, list)),
    card("Latest runs", {}, latest),
  );
  api("/runs", { query: { limit: 5 } })
    .then((page) =>
      fill(
        latest,
        table(
          [
            ["Run", (r) => h("a", { href: `#/runs/${r.id}`, testid: `latest-run-${r.id}` }, `#${r.id}`)],
            ["Kind", (r) => r.kind],
            ["Status", (r) => pill(r.status)],
            ["Created", (r) => when(r.created_at)],
          ],
          page.runs,
          { testid: "latest-runs", empty: "no run yet: create a session and explore" },
        ),
        page.total > page.runs.length ? h("p", { class: "small" }, h("a", { href: "#/runs" }, `all ${page.total} runs`)) : null,
      ),
    )
    .catch((err) => fill(latest, errorBox(err.message)));

  let timer = null;
  let stopped = false;
  const refresh = async () => {
    try {
      const sessions = await api("/sessions");
      if (stopped) return;
      fill(
        list,
        table(
          [
            ["Id", (s) => h("a", { href: `#/sessions/${s.id}`, testid: `session-link-${s.id}` }, `#${s.id}`)],
            ["Kind", (s) => s.kind],
            ["Seed", (s) => s.seed],
            ["Status", (s) => pill(s.status, `session-status-${s.id}`)],
            ["Tower", (s) => (s.tower ? `${s.tower.layers} layers, ${s.tower.blocks} blocks` : "—")],
            ["Job", (s) => (s.job_id ? `job ${s.job_id}` : "—")],
            ["Created", (s) => when(s.created_at)],
          ],
          sessions,
          { testid: "sessions-table", rowTestid: (s) => `session-row-${s.id}`, empty: "no session open: create one" },
        ),
      );
    } catch (err) {
      if (!stopped) fill(list, errorBox(err.message));
    }
    if (!stopped) timer = setTimeout(refresh, POLL_MS);
  };
  refresh();
  return () => {
    stopped = true;
    clearTimeout(timer);
  };
}
