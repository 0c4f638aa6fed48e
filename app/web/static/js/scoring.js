/* Scoring: KVRes Tables 1 and 2 per data set (consensus or one reviewer; a lead's adjudication
   counts as the manual verdict), agreement, and the disagreements, linked to the adjudication
   page for leads. */
"use strict";
(() => {
  const { api, el, num, pct, query, fillTable, fillForm, pill } = KV;
  const form = document.getElementById("scoring-filters");
  const params = new URLSearchParams(location.search);
  let report = null;

  async function modelSets() {
    const sets = await api("/model-sets" + query({ dataset_id: form.dataset_id.value }));
    form.model_set_id.replaceChildren(...sets.map((m) => el("option", { value: m.id }, `${m.name} v${m.version}`)));
  }

  const cell = (v) => el("td", { class: "num" }, v);

  function tables() {
    const judge = form.judge.value;
    const table = judge ? report.per_reviewer.find((t) => t.reviewer === judge) : report.consensus;
    const label = judge ? `by ${judge}` : "by consensus";
    document.getElementById("t1-judge").textContent = label;
    document.getElementById("t2-judge").textContent = label;
    const rows = [...table.rows, table.total];
    document.getElementById("t1-unreviewed").hidden = table.total.unreviewed < table.total.poses;
    fillTable(document.getElementById("table1"), rows.map((r) => el("tr", { class: r === table.total ? "total" : "" },
      el("td", {}, r.data_set), cell(r.poses), cell(r.found_automatic), cell(r.found_manual),
      cell(r.true_positives), cell(r.true_negatives), cell(r.false_positives), cell(r.false_negatives),
      cell(r.undecided), cell(r.unreviewed), cell(pct(r.one_minus_false_positive_rate)))));
    fillTable(document.getElementById("table2"), rows.map((r) => el("tr", { class: r === table.total ? "total" : "" },
      el("td", {}, r.data_set), cell(r.poses), cell(r.found_automatic), cell(r.found_manual),
      cell(r.false_positives), cell(pct(r.false_positive_rate)))));
  }

  function kappaRow(name, k) {
    return el("tr", {}, el("td", {}, name), cell(num(k.kappa, 3)), cell(k.low === null ? "–" : `${num(k.low, 2)} – ${num(k.high, 2)}`),
      cell(k.n_items), cell(pct(k.observed_agreement)), el("td", { class: "muted", title: k.reason || "" }, k.method + (k.reason ? " · " + k.reason : "")));
  }

  async function load() {
    if (!form.model_set_id.value) return;
    document.getElementById("page-error").hidden = true;
    report = await api(`/datasets/${form.dataset_id.value}/scoring` + query({ model_set_id: form.model_set_id.value }));
    const judge = form.judge.value;
    form.judge.replaceChildren(el("option", { value: "" }, "consensus"), ...report.reviewers.map((r) => el("option", { value: r }, r)));
    form.judge.value = report.reviewers.includes(judge) ? judge : "";
    tables();
    const a = report.agreement;
    fillTable(document.getElementById("agreement"), a ? [
      ...a.pairs.map((p) => kappaRow(`${p.a} · ${p.b} (Cohen)`, p)), kappaRow("all reviewers (Fleiss)", a.overall)] : []);
    document.getElementById("agreement-empty").hidden = !!a;
    const n = report.reviewers.length;
    document.getElementById("agreement-count").textContent = n === 0 ? "no reviewer has" : n === 1 ? `only one reviewer (${report.reviewers[0]}) has` : `${n} reviewers have`;
    fillTable(document.getElementById("disagreements"), report.disagreements.map((d) => el("tr", {},
      el("td", {}, el("a", { href: KV.reviewLink(d.detection_id, { dataset_id: form.dataset_id.value, model_set_id: form.model_set_id.value, from: "scoring" }) }, d.pose_key)),
      cell(d.sol), el("td", {}, d.data_set), el("td", {}, pill(d.auto_verdict || "none", d.auto_verdict)),
      cell(d.n_found ?? "–"), cell(d.n_not_found ?? "–"), cell(d.n_unsure ?? "–"),
      el("td", {}, d.verdicts ? Object.entries(d.verdicts).map(([k, v]) => `${k}: ${v}`).join(", ") : "hidden (blind)"),
      el("td", {}, pill(d.state.replaceAll("_", " "), d.state)),
      el("td", {}, d.adjudication_url ? el("a", { href: d.adjudication_url, class: "settle" }, d.state.startsWith("adjudicated") ? "review the settlement" : "settle") : ""))));
    document.getElementById("disagreements-empty").hidden = report.disagreements.length > 0;
  }

  form.dataset_id.addEventListener("change", async () => { await modelSets(); load(); });
  form.model_set_id.addEventListener("change", load);
  form.judge.addEventListener("change", tables);
  form.addEventListener("submit", (e) => { e.preventDefault(); load(); });
  (async () => {
    if (params.get("dataset_id")) form.dataset_id.value = params.get("dataset_id");
    await modelSets();
    fillForm(form, new URLSearchParams({ ...(params.get("model_set_id") ? { model_set_id: params.get("model_set_id") } : {}) }));
    await load();
    setInterval(() => { if (document.visibilityState === "visible") load().catch(KV.showError); }, 10000);
  })();
})();
