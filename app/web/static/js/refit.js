/* HIPS refit page: start a refit job from the form, follow its progress and log, show the
   fit's residuals before and after and the links to the new set. */
"use strict";
(() => {
  const { api, el, num, query, showError } = KV;
  const form = document.getElementById("refit-form");
  const box = document.getElementById("refit-job");
  const params = new URLSearchParams(location.search);

  // Offer only the model sets of the chosen dataset's rig (a refit starts from one of them).
  function limitModelSets() {
    const chosen = form.dataset_id.selectedOptions[0];
    const rig = chosen ? chosen.dataset.rig : null;
    let first = null;
    for (const o of form.model_set_id.options) {
      o.hidden = rig !== null && o.dataset.rig !== rig;
      if (!o.hidden && first === null) first = o;
    }
    const current = form.model_set_id.selectedOptions[0];
    if (first && (!current || current.hidden)) form.model_set_id.value = first.value;
  }

  function body() {
    const f = new FormData(form);
    const n = (k) => (f.get(k) ? Number(f.get(k)) : null);
    const tags = String(f.get("data_sets") || "").split(",").map((s) => s.trim()).filter(Boolean);
    const target = String(f.get("target_m") || "").split(",").map((s) => s.trim()).filter(Boolean).map(Number);
    return {
      model_set_id: Number(f.get("model_set_id")), subset: f.get("subset"), weights: f.get("weights"),
      loss: f.get("loss"), name: f.get("name"), sol_min: n("sol_min"), sol_max: n("sol_max"),
      data_sets: tags.length ? tags : null, resolution: f.get("resolution") || null,
      target_m: target.length ? target : null,
    };
  }

  // The fit's residual statistics before and after (mm), as far as the result has them.
  function statsTable(refit) {
    const before = refit.before || {}, after = refit.after || {};
    const keys = [...new Set([...Object.keys(before), ...Object.keys(after)])].filter((k) => /_(mm|px)$/.test(k));
    if (!keys.length) return null;
    const label = (k) => { const [, name, unit] = k.match(/^(.*)_(mm|px)$/); return `${name.replace(/_/g, " ")} (${unit})`; };
    return el("table", { class: "data", id: "refit-stats", style: "max-width: 460px" },
      el("thead", {}, el("tr", {}, el("th", {}, `fitted data (${before.count ?? "–"} detections)`), el("th", { class: "num" }, "before"), el("th", { class: "num" }, "after"))),
      el("tbody", {}, ...keys.map((k) => el("tr", {}, el("td", {}, label(k)), el("td", { class: "num" }, num(before[k])), el("td", { class: "num" }, num(after[k]))))));
  }

  async function follow(id) {
    box.hidden = false;
    document.getElementById("job-id").textContent = id;
    let after = 0;
    for (;;) {
      const job = await api(`/jobs/${id}`);
      document.getElementById("job-status").textContent = job.status;
      const bar = document.getElementById("job-progress");
      bar.max = Math.max(job.progress_total, 1); bar.value = job.progress_done;
      const lines = await api(`/jobs/${id}/log?after_id=${after}`);
      for (const line of lines) { after = line.id; document.getElementById("job-log").append(el("li", {}, line.message)); }
      if (["succeeded", "failed", "cancelled"].includes(job.status)) {
        const r = job.result || {};
        const out = [];
        if (job.error) out.push(el("p", { class: "error" }, job.error.split("\n")[0]));
        if (r.refit && r.refit.reason && !r.model_set) out.push(el("p", { class: "error" }, `No model set was made: ${r.refit.reason}`));
        if (r.refit) out.push(statsTable(r.refit));
        if (r.refit && r.refit.warnings && r.refit.warnings.length) out.push(el("ul", { class: "error" }, ...r.refit.warnings.map((w) => el("li", {}, w))));
        if (r.model_set) {
          out.push(el("p", {}, `New model set ${r.model_set.name} v${r.model_set.version}; its detect job ${r.detect_job_id ?? ""} is queued for the trend. `,
            el("a", { href: `/api/v1/model-sets/${r.model_set_id}/files/models.zip` }, "JPL files (zip)"), " · ",
            el("a", { href: "/compare" + query({ dataset_id: job.params.dataset_id, model_set_id: [job.params.model_set_id, r.model_set_id] }) }, "compare with the starting set")));
        }
        document.getElementById("job-result").replaceChildren(...out.filter(Boolean));
        return;
      }
      await new Promise((ok) => setTimeout(ok, 1000));
    }
  }

  form.dataset_id.addEventListener("change", limitModelSets);
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    try {
      const job = await api(`/datasets/${form.dataset_id.value}/refit`, { method: "POST", body: body() });
      document.getElementById("job-log").replaceChildren();
      document.getElementById("job-result").replaceChildren();
      document.getElementById("page-error").hidden = true;
      follow(job.id).catch(showError);
    } catch (error) { showError(error); }
  });
  if (params.get("dataset_id")) form.dataset_id.value = params.get("dataset_id");
  limitModelSets();
  if (params.get("model_set_id")) form.model_set_id.value = params.get("model_set_id");
  // /refit?job=ID shows that refit's log and result (the dashboard's jobs table links here).
  if (params.get("job")) {
    api(`/jobs/${Number(params.get("job"))}`).then((job) => {
      // The form shows the dataset and starting set the job refitted.
      form.dataset_id.value = job.params.dataset_id; limitModelSets();
      for (const [k, v] of Object.entries(job.params)) {
        if (form.elements[k] && k !== "dataset_id" && v !== null && v !== undefined) form.elements[k].value = Array.isArray(v) ? v.join(", ") : v;
      }
      return follow(job.id);
    }).catch(showError);
  }
})();
