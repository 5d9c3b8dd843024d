// A job's progress in words: units done of the total, what it does now and the time left
// (the API's Progress: {done, total, unit, phase, eta_s}).

/** "2 / 5 towers · tower 3 of 5, push 14 · about 4 min left" (or "waiting…" before it opens). */
export function progressWords(p) {
  if (!p || !(p.total > 0)) return "waiting…";
  const parts = [`${p.done} / ${p.total} ${p.unit}`];
  if (p.phase) parts.push(p.phase);
  if (p.eta_s != null && p.done < p.total) parts.push(`about ${timeLeft(p.eta_s)} left`);
  return parts.join(" · ");
}

/** Seconds as a person reads a wait: "40 s", "4 min", "2 h 10 min". */
export function timeLeft(seconds) {
  if (seconds < 60) return `${Math.max(1, Math.round(seconds))} s`;
  if (seconds < 3600) return `${Math.round(seconds / 60)} min`;
  const hours = Math.floor(seconds / 3600);
  return `${hours} h ${Math.round((seconds - 3600 * hours) / 60)} min`;
}

/** The bar's width: the share of units done. */
export function progressFraction(p) {
  return p && p.total > 0 ? Math.min(1, p.done / p.total) : 0;
}
