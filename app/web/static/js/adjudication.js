/* Adjudication: the lead's queue of disputed and unsure detections, each with every verdict,
   its comment and history, settled with a verdict and a reason; the dataset's review policy
   and its curation history. */
"use strict";
(() => {
  const { api, el, query, when, pill, fillForm, toast } = KV;
  const role = document.currentScript.dataset.role;
  const lead = role === "lead" || role === "admin";
  const form = document.getElementById("adjudication-filters");
  const policyForm = document.getElementById("policy-form");
  const params = new URLSearchParams(location.search);
  const label = (s) => (s || "").replaceAll("_", " ");

  async function modelSets() {
    if (!form.dataset_id.value) return;
    const sets = await api("/model-sets" + query({ dataset_id: form.dataset_id.value }));
    form.model_set_id.replaceChildren(el("option", { value: "" }, "all"),
      ...sets.map((m) => el("option", { value: m.id }, `${m.name} v${m.version}`)));
  }

  function reviewsTable(item) {
    const d = item.detection;
    const names = Object.fromEntries((d.reviews || []).map((r) => [r.user_id, r.reviewer]));
    return [
      el("table", { class: "data reviews" },
        el("thead", {}, el("tr", {}, el("th", {}, "Reviewer"), el("th", {}, "Verdict"), el("th", {}, "Comment"), el("th", {}, "Given"))),
        el("tbody", {}, ...(d.reviews || []).map((r) => el("tr", { "data-reviewer": r.reviewer },
          el("td", {}, r.reviewer), el("td", {}, pill(label(r.verdict), r.verdict)),
          el("td", {}, r.comment || "–", r.carried_from_detection_id ? el("span", { class: "muted" }, ` (carried over from detection ${r.carried_from_detection_id})`) : null),
          el("td", {}, when(r.updated_at)))))),
      el("details", {}, el("summary", {}, `history: ${item.history.length} verdicts, ${item.adjudications.length} adjudications`),
        el("ol", { class: "history" },
          ...item.history.map((h) => el("li", {}, `${when(h.created_at)} · ${names[h.user_id] || "user " + h.user_id} · ${label(h.verdict)} (v${h.version})${h.comment ? " · " + h.comment : ""}`)),
          ...item.adjudications.map((a) => el("li", {}, `${when(a.created_at)} · lead ${a.lead} · ${label(a.verdict)} · ${a.reason}${a.active ? "" : a.reopened_at ? " · reopened " + when(a.reopened_at) : " · superseded"}`)))),
    ];
  }

  function settleForm(d) {
    const reason = el("textarea", { name: "reason", placeholder: "why (required)", required: "" });
    const box = el("form", { class: "settle" },
      el("label", { class: "check" }, el("input", { type: "radio", name: "verdict", value: "found", required: "" }), " found"),
      el("label", { class: "check" }, el("input", { type: "radio", name: "verdict", value: "not_found" }), " not found"),
      reason, el("button", { type: "submit", class: "primary" }, "Settle"));
    box.addEventListener("submit", async (event) => {
      event.preventDefault();
      const verdict = box.querySelector("input[name=verdict]:checked");
      try {
        await api(`/detections/${d.id}/adjudication`, { method: "POST", body: { verdict: verdict.value, reason: reason.value } });
      } catch (error) { KV.showError(error); return; }
      toast(`detection ${d.id} settled: ${label(verdict.value)}`);
      await Promise.all([load(), audit()]);
    });
    return box;
  }

  function card(item, focus) {
    const d = item.detection;
    const residual = d.residual ? `${d.residual.residual_mm.toFixed(2)} mm` : "no residual";
    return el("div", { class: `card adjudication-item ${d.consensus}${focus ? " focus" : ""}`, "data-detection": d.id },
      el("h3", {}, pill(label(d.consensus), d.consensus), ` detection ${d.id} · pose ${d.pose_key} · sol ${d.sol} · `,
        pill(d.auto_verdict || "not detected", d.auto_verdict), ` ${residual} `,
        el("a", { href: "/review" + query({ detection: d.id, queue: "", mine_unreviewed: "" }) }, "open images")),
      ...reviewsTable(item), settleForm(d));
  }

  async function load() {
    const p = { dataset_id: form.dataset_id.value, model_set_id: form.model_set_id.value };
    document.getElementById("queue-card").hidden = !lead;
    document.getElementById("not-lead").hidden = lead;
    if (!lead || !p.dataset_id) return;
    const items = await api("/adjudication" + query(p));
    const focus = Number(params.get("detection"));
    items.sort((a, b) => (b.detection.id === focus) - (a.detection.id === focus));
    document.getElementById("adjudication-list").replaceChildren(...items.map((i) => card(i, i.detection.id === focus)));
    document.getElementById("adjudication-count").textContent = `${items.length} detection${items.length === 1 ? "" : "s"}`;
    document.getElementById("adjudication-empty").hidden = items.length > 0;
  }

  async function policy() {
    if (!form.dataset_id.value) return;
    const pol = await api(`/datasets/${form.dataset_id.value}/review-policy`);
    fillForm(policyForm, new URLSearchParams(Object.entries(pol).filter(([, v]) => v !== false).map(([k, v]) => [k, v === true ? "on" : String(v)])));
    for (const box of policyForm.querySelectorAll("input[type=checkbox]")) box.checked = pol[box.name] === true;
    document.getElementById("policy-dataset").textContent = form.dataset_id.selectedOptions[0]?.textContent || "";
    for (const input of policyForm.elements) input.disabled = !lead;
    document.getElementById("policy-note").textContent = lead ? "" : "only leads and admins change the policy";
  }

  function describeEvent(e) {
    const d = e.detail || {};
    const who = e.username || "the system";
    const what = {
      review: () => `${who} judged detection ${e.detection_id}: ${label(d.verdict)}${d.comment ? " · " + d.comment : ""}`,
      carry_over: () => `verdicts carried over to detection ${e.detection_id} from ${d.from_detection_id} (${d.distance_px} px)`,
      adjudicate: () => `${who} settled detection ${e.detection_id}: ${label(d.verdict)} · ${d.reason}`,
      reopen: () => `${who} reopened the adjudication of detection ${e.detection_id}`,
      policy: () => `${who} set the review policy: ${d.after.required_verdicts} verdicts${d.after.review_all ? ", review all" : ""}`,
      export: () => `${who} exported ${d.rows} rows (job ${d.job_id})`,
      refit: () => `${who} refitted ${d.model_set.name} v${d.model_set.version} on ${d.rows} rows (job ${d.job_id})`,
    }[e.action];
    return `${when(e.at)} · ${what ? what() : e.action}`;
  }

  async function audit() {
    if (!form.dataset_id.value) return;
    const events = await api(`/datasets/${form.dataset_id.value}/audit` + query({ limit: 200 }));
    document.getElementById("audit-list").replaceChildren(...events.reverse().map((e) => el("li", { "data-action": e.action }, describeEvent(e))));
    document.getElementById("audit-empty").hidden = events.length > 0;
  }

  policyForm.addEventListener("submit", async (event) => {
    event.preventDefault();
    const body = { required_verdicts: Number(policyForm.required_verdicts.value) };
    for (const box of policyForm.querySelectorAll("input[type=checkbox]")) body[box.name] = box.checked;
    try {
      await api(`/datasets/${form.dataset_id.value}/review-policy`, { method: "PUT", body });
    } catch (error) { KV.showError(error); return; }
    toast("policy saved; every consensus recomputed");
    await Promise.all([load(), policy(), audit()]);
  });
  form.dataset_id.addEventListener("change", async () => { await modelSets(); await Promise.all([load(), policy(), audit()]); });
  form.addEventListener("submit", (event) => { event.preventDefault(); load(); });
  (async () => {
    if (params.get("dataset_id")) form.dataset_id.value = params.get("dataset_id");
    await modelSets();
    if (params.get("model_set_id")) form.model_set_id.value = params.get("model_set_id");
    await Promise.all([load(), policy(), audit()]);
  })().catch(KV.showError);
})();
