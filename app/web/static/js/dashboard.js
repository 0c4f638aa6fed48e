/* Dashboard: the catalogue, headline residuals per model set, what needs review, jobs. */
"use strict";
(() => {
  const { api, el, num, pct, when, fillTable } = KV;

  function reviewLinks(p) {
    const base = { dataset_id: p.dataset_id, model_set_id: p.model_set_id, queue: "true" };
    const link = (text, n, extra) =>
      el("a", { href: "/review" + KV.query({ ...base, ...extra }), class: "pill" + (n ? "" : " muted") }, `${n} ${text}`);
    return el("span", {},
      link("to review", p.review.mine, { mine_unreviewed: "true" }),
      link("over spec", p.review.over_spec, { residual_min_mm: "10", mine_unreviewed: "false" }),
      link("near boundary", p.review.near_boundary, { mine_unreviewed: "false" }));
  }

  async function loadSummary() {
    const s = await api("/summary");
    fillTable(document.getElementById("rigs-table"), s.rigs.length ? s.rigs.map((r) =>
      el("tr", {}, el("td", {}, el("b", {}, r.name), " ", el("span", { class: "muted" }, r.description)),
        el("td", { class: "num" }, r.datasets), el("td", { class: "num" }, r.model_sets))) : [emptyRow(3, "none yet")]);
    const setName = Object.fromEntries(s.model_sets.map((m) => [m.id, `${m.name} v${m.version}`]));
    fillTable(document.getElementById("datasets-table"), s.datasets.length ? s.datasets.map((d) =>
      el("tr", { "data-dataset": d.id }, el("td", {}, d.name), el("td", {}, d.rig), el("td", {}, d.source_format), el("td", { class: "num" }, d.poses),
        el("td", {}, ...d.model_set_ids.map((id) => detectButton(d, id, setName[id] || `set ${id}`))))) : [emptyRow(5, "none yet")]);
    fillTable(document.getElementById("model-sets-table"), s.model_sets.length ? s.model_sets.map((m) =>
      el("tr", { title: m.provenance }, el("td", {}, m.rig), el("td", {}, m.name), el("td", { class: "num" }, m.version))) : [emptyRow(3, "none yet")]);
    document.getElementById("start-here").hidden = s.datasets.length > 0;
    const rows = s.pairs.map((p) => {
      const over = p.summary.frac_over_spec;
      return el("tr", { "data-dataset": p.dataset_id, "data-model-set": p.model_set_id },
        el("td", {}, p.dataset), el("td", {}, p.model_set),
        el("td", { class: "num" }, p.detections), el("td", { class: "num" }, p.found), el("td", { class: "num" }, p.accepted),
        el("td", { class: "num" }, num(p.summary.mean_mm)), el("td", { class: "num" }, num(p.summary.median_mm)),
        el("td", { class: "num" }, num(p.summary.p95_mm)),
        el("td", { class: "num" + (over > 0 ? " over" : "") }, pct(over)),
        el("td", {}, reviewLinks(p)),
        el("td", {}, ...[["trend", "/trend"], ["scoring", "/scoring"], ["refit", "/refit"], ["compare", "/compare"]].flatMap(([text, href], i) =>
          [i ? " · " : null, el("a", { href: href + KV.query({ dataset_id: p.dataset_id, model_set_id: p.model_set_id }) }, text)].filter(Boolean))));
    });
    fillTable(document.getElementById("headline-table"), rows);
    document.getElementById("headline-empty").hidden = rows.length > 0;
  }

  const emptyRow = (span, text) => el("tr", {}, el("td", { colspan: span, class: "empty" }, text));

  // One button per model set of the dataset: queue a detect job (again, if it has run).
  function detectButton(d, modelSetId, name) {
    const done = d.detected_model_set_ids.includes(modelSetId);
    return el("button", { type: "button", class: "small", title: done ? "detect again (replaces this set's detections)" : "detect, triangulate and compute the residuals",
      onclick: async (event) => {
        event.target.disabled = true;
        try { await api(`/datasets/${d.id}/detect`, { method: "POST", body: { model_set_id: modelSetId } }); KV.toast(`detect queued: ${d.name} · ${name}`); loadJobs(); }
        catch (error) { KV.showError(error); } finally { event.target.disabled = false; }
      } }, (done ? "↻ " : "") + name);
  }

  function progress(job) {
    const total = job.progress_total || 0;
    const share = total ? job.progress_done / total : job.status === "succeeded" ? 1 : 0;
    return el("div", { class: "bar", title: `${job.progress_done} / ${total}` },
      el("i", { style: `width:${(100 * share).toFixed(1)}%` }), el("span", {}, `${job.progress_done} / ${total}`));
  }

  function resultText(job) {
    if (job.error && job.status === "succeeded") return `succeeded with ${job.failure_count} failures: ` + job.error.split("\n")[0];
    if (job.error) return job.error.split("\n")[0];
    const r = job.result || {};
    if (job.kind === "detect" && r.summary) return `${r.found}/${r.detections} found · median ${num(r.summary.median_mm)} mm`;
    if (job.kind === "ingest" && r.poses !== undefined) {
      return `${r.poses} poses` + (r.problems && r.problems.length ? `, ${r.problems.length} problems` : "")
        + (r.missing && r.missing.length ? " · no arm model: detection needs one" : "");
    }
    if (job.kind === "export" && r.rows !== undefined) return `${r.rows} rows`;
    if (job.kind === "refit" && r.model_set) {
      const f = r.refit || {};
      return `${r.model_set.name} v${r.model_set.version} · fitted mean ${num(f.before && f.before.mean_mm)} → ${num(f.after && f.after.mean_mm)} mm`;
    }
    if (job.kind === "refit" && r.refit && r.refit.reason) return `no set made: ${r.refit.reason}`;
    if (job.kind === "diagnose" && r.detections !== undefined) {
      const causes = (r.findings || []).map((f) => f.cause).join(", ") || "no finding";
      return `${r.detections} detections · ${causes}`;
    }
    return "";
  }

  // What to do with a job: follow its pages, or cancel it while it runs.
  function jobActions(job) {
    const links = [];
    if (job.status === "succeeded" && job.kind === "refit") links.push(el("a", { href: `/refit?job=${job.id}` }, "result"));
    if (job.status === "succeeded" && job.kind === "diagnose") links.push(el("a", { href: `/diagnosis?job=${job.id}` }, "findings"));
    if (job.status === "succeeded" && job.kind === "export") links.push(el("a", { href: "/export" }, "files"));
    if (job.failure_count > 0) links.push(el("a", { href: `/api/v1/jobs/${job.id}/failures`, class: "job-failures" }, `${job.failure_count} failed`));
    if ((job.status === "queued" || job.status === "running") && !job.cancel_requested) {
      links.push(el("button", { type: "button", class: "small", onclick: async () => {
        try { await api(`/jobs/${job.id}/cancel`, { method: "POST" }); loadJobs(); } catch (error) { KV.showError(error); }
      } }, "cancel"));
    }
    return el("td", {}, ...links);
  }

  let active = false;
  async function loadJobs() {
    const jobs = await api("/jobs?limit=12");
    document.getElementById("jobs-empty").hidden = jobs.length > 0;
    fillTable(document.getElementById("jobs-table"), jobs.map((j) =>
      el("tr", { "data-job": j.id }, el("td", { class: "num" }, j.id), el("td", {}, j.kind),
        el("td", { class: "status-" + j.status }, j.status + (j.cancel_requested ? " (cancelling)" : "")),
        el("td", {}, progress(j)), el("td", {}, when(j.started_at)), el("td", { class: "muted" }, resultText(j)), jobActions(j))));
    const running = jobs.some((j) => j.status === "running" || j.status === "queued");
    if (active && !running) loadSummary();
    active = running;
    document.getElementById("updated").textContent = "updated " + new Date().toLocaleTimeString();
  }

  const ingest = document.getElementById("ingest-form");
  if (ingest) ingest.addEventListener("submit", async (event) => {
    event.preventDefault();
    const body = {
      path: ingest.path.value.trim(),
      name: ingest.name.value.trim() || null,
      arm: ingest.arm.value.trim() || null,
    };
    try { await api("/datasets/ingest", { method: "POST", body }); KV.toast(`ingest queued: ${body.path}`); ingest.reset(); loadJobs(); }
    catch (error) { KV.showError(error); }
  });

  loadSummary();
  loadJobs();
  setInterval(() => loadJobs().catch(KV.showError), 2000);
})();
