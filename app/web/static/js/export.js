/* Export: start an export job for a dataset and model set; list the exports with their files. */
"use strict";
(() => {
  const { api, el, query, when, fillTable } = KV;
  const form = document.getElementById("export-form");
  const names = {};

  async function modelSets() {
    if (!form.dataset_id.value) return;
    const sets = await api("/model-sets" + query({ dataset_id: form.dataset_id.value }));
    form.model_set_id.replaceChildren(...sets.map((m) => el("option", { value: m.id }, `${m.name} v${m.version}`)));
  }

  async function list() {
    const [jobs, sets] = await Promise.all([api("/jobs?kind=export&limit=50"), api("/model-sets")]);
    sets.forEach((m) => (names[m.id] = `${m.name} v${m.version}`));
    const datasets = Object.fromEntries([...form.dataset_id.options].map((o) => [o.value, o.textContent]));
    fillTable(document.getElementById("exports-table"), jobs.map((j) => {
      const files = j.status === "succeeded" ? [
        el("a", { href: `/api/v1/jobs/${j.id}/files/detections.csv`, download: "" }, "CSV"), " · ",
        el("a", { href: `/api/v1/jobs/${j.id}/files/detections.json`, download: "" }, "JSON"), " · ",
        el("a", { href: `/api/v1/jobs/${j.id}/files/manifest.json`, download: "" }, "manifest"),
        ...((j.result && j.result.files || []).includes("dataset/") ? [" · ", el("a", { href: `/api/v1/jobs/${j.id}/files/dataset.zip`, download: "" }, "v1 dataset (zip)")] : []),
      ] : [j.error || ""];
      return el("tr", { "data-job": j.id }, el("td", { class: "num" }, j.id), el("td", {}, datasets[j.params.dataset_id] || j.params.dataset_id),
        el("td", {}, names[j.params.model_set_id] || j.params.model_set_id), el("td", { class: "status-" + j.status }, j.status),
        el("td", { class: "num" }, j.result && j.result.rows !== undefined ? j.result.rows : "–"), el("td", {}, when(j.finished_at)), el("td", {}, ...files));
    }));
    document.getElementById("exports-empty").hidden = jobs.length > 0;
    return jobs;
  }

  async function poll() {
    const jobs = await list();
    if (jobs.some((j) => j.status === "queued" || j.status === "running")) setTimeout(poll, 700);
  }

  form.dataset_id.addEventListener("change", modelSets);
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    try {
      await api(`/datasets/${form.dataset_id.value}/export`, { method: "POST", body: { model_set_id: Number(form.model_set_id.value) } });
    } catch (error) { KV.showError(error); return; }
    poll();
  });
  modelSets().catch(KV.showError);
  poll().catch(KV.showError);
})();
