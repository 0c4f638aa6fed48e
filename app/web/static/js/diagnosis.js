/* Diagnosis page: start a diagnose job, then show its findings (estimates, uncertainties,
   gain, the factor a finding follows), the unexplained verdict in words with its plot and what
   data would separate unsure candidates, each driven finding against its factor, the residual
   against each factor, the image-plane residual fields of both cameras
   and the 3D components; click a point to open its pose in the review page. */
"use strict";

(() => {
  const { api, query, el, num, toast } = KV;
  const form = document.getElementById("diagnose-form");
  const jobsSelect = document.getElementById("diagnose-jobs");
  const statusText = document.getElementById("diagnose-status");
  const colours = { nominal: "#2f6db5", extended: "#e08a1e", x: "#c0392b", y: "#27ae60", z: "#2f6db5" };
  let doc = null, jobId = null, plots = [];

  const fmt = (v) => (v === null || v === undefined ? "–" : Array.isArray(v) ? "[" + v.map((x) => Number(x).toPrecision(3)).join(", ") + "]" : Number(v).toPrecision(3));
  const label = (f) => `${f.cause}(${Object.entries(f.params).map(([k, v]) => `${k}=${v}`).join(", ")})`;
  const encoderScale = (f) => f.driver && f.cause === "joint_offset" && f.driver.factor === `joint${f.params.joint}`;

  function follows(f) {
    if (!f.driver) return "–";
    const key = Object.keys(f.driver.per_unit)[0];
    const rate = `${fmt(f.driver.per_unit[key])} ± ${fmt(f.driver.per_unit_stderr[key])} per unit of ${f.driver.factor} (from ${fmt(f.driver.reference)})`;
    if (!encoderScale(f)) return rate;
    const pct = 100 * f.driver.per_unit[key];
    return `${rate}: an encoder scale error, joint ${f.params.joint} reads ${Math.abs(pct).toFixed(2)} % ${pct > 0 ? "short" : "long"}`;
  }
  const groupText = (c) => `${label(c)}${c.driver ? ` following ${c.driver.factor}` : ""}: ${fmt(Object.values(c.estimate)[0])}`;

  function reviewLink(i) {
    const det = doc.detection_id && doc.detection_id[i];
    if (det === null || det === undefined) return null;
    return KV.reviewLink(det, { model_set_id: doc.model_set_id, dataset_id: doc.dataset_id, from: "diagnosis" });
  }

  function findings() {
    const d = doc.diagnosis;
    document.getElementById("diagnosis-model-set").textContent = `model set ${d.model_set}, ${doc.rows} accepted detections`;
    const b = d.baseline || {};
    const held = d.held_out || {};
    document.getElementById("diagnosis-baseline").replaceChildren(
      el("span", {}, "training RMS ", el("b", {}, num(b.train_rms_px) + " px")),
      el("span", {}, "held-out RMS ", el("b", {}, num(b.test_rms_px) + " px")),
      el("span", {}, "held-out mean, nominal ", el("b", {}, num(b.test_mean_mm) + " mm")),
      el("span", {}, "extended ", el("b", {}, num(held.extended && held.extended.mean_mm) + " mm")),
      el("span", {}, "over spec, nominal ", el("b", {}, num(held.nominal && 100 * held.nominal.frac_over_spec, 1) + " %")));
    const rows = d.findings.map((f, i) => {
      const key = Object.keys(f.estimate)[0];
      const onset = f.onset_sol === null ? "throughout" : `${f.onset_sol}` + (f.onset_sol_range ? ` (${f.onset_sol_range[0]}–${f.onset_sol_range[1]})` : "");
      const drift = f.drift_per_sol === null ? "–" : `${fmt(f.drift_per_sol)} ± ${fmt(f.drift_stderr)}`;
      const group = f.confounded_with.map(groupText).join("; ") || "–";
      return el("tr", { class: "finding" }, el("td", {}, i + 1), el("td", {}, label(f)),
        el("td", {}, `${key} = ${fmt(f.estimate[key])} ± ${fmt(f.stderr[key])}`), el("td", {}, onset), el("td", {}, drift),
        el("td", { class: "follows" }, follows(f)),
        el("td", {}, num(f.test_mean_mm_after)), el("td", {}, num(f.gain)), el("td", {}, group));
    });
    document.querySelector("#findings tbody").replaceChildren(...rows);
    document.getElementById("no-findings").hidden = d.findings.length > 0;
    const dropped = d.not_confirmed || [];
    const nc = document.getElementById("not-confirmed");
    nc.hidden = dropped.length === 0;
    nc.textContent = dropped.length ? "Not confirmed (selected on the training poses, but no better on held-out data, so not reported): " +
      dropped.map((f) => `${label(f)}${f.driver ? ` following ${f.driver.factor}` : ""}, gain ${num(f.gain)}`).join("; ") : "";
    const ext = doc.extended || {};
    document.getElementById("save-extended").hidden = !(ext.arm || ext.models);
  }

  function nearest(u, xs, ys, event) {
    const rect = u.over.getBoundingClientRect();
    const cx = event.clientX - rect.left, cy = event.clientY - rect.top;
    let best = -1, bestD = 12 * 12;
    xs.forEach((x, i) => {
      if (x === null || ys[i] === null) return;
      const dx = u.valToPos(x, "x") - cx, dy = u.valToPos(ys[i], "y") - cy;
      if (dx * dx + dy * dy < bestD) { bestD = dx * dx + dy * dy; best = i; }
    });
    return best;
  }

  function scatter(holder, xs, series, xlabel, ylabel) {
    const order = xs.map((_, i) => i).filter((i) => xs[i] !== null).sort((a, b) => xs[a] - xs[b]);
    const data = [order.map((i) => xs[i]), ...series.map((s) => order.map((i) => s.values[i]))];
    const opts = {
      width: holder.clientWidth || 800, height: 300, legend: { show: true },
      scales: { x: { time: false } }, cursor: { points: { show: false } },
      axes: [{ label: xlabel, stroke: "#4a5566" }, { label: ylabel, stroke: "#4a5566" }],
      series: [{}, ...series.map((s) => ({ label: s.label, stroke: s.colour, paths: () => null, points: { show: true, size: 6, stroke: s.colour, fill: s.colour } }))],
    };
    holder.replaceChildren();
    const u = new uPlot(opts, data, holder);
    u.over.addEventListener("click", (event) => {
      const k = nearest(u, data[0], data[1], event);
      const link = k >= 0 ? reviewLink(order[k]) : null;
      if (link) location.href = link;
    });
    u.over.title = "click a point to open its pose";
    plots.push(u);
    return u;
  }

  function factorPlot() {
    const s = doc.structure;
    const f = document.getElementById("factor").value, c = document.getElementById("component").value;
    scatter(document.getElementById("factor-plot"), s.nominal.factors[f],
      [{ label: "nominal", colour: colours.nominal, values: s.nominal.residuals[c] },
       { label: "extended", colour: colours.extended, values: s.extended.residuals[c] }], f, c);
  }

  function quiver(camera) {
    const s = document.getElementById("quiver-extended").checked ? doc.structure.extended : doc.structure.nominal;
    const canvas = document.getElementById(`quiver-${camera}`);
    const ctx = canvas.getContext("2d");
    const us = s.factors[`${camera}_sample`] || [], vs = s.factors[`${camera}_line`] || [];
    const du = s.residuals[`${camera}_du_px`] || [], dv = s.residuals[`${camera}_dv_px`] || [];
    const size = 1024, w = canvas.width, h = canvas.height;
    const lengths = du.map((x, i) => Math.hypot(x || 0, dv[i] || 0)).filter((x) => x > 0).sort((a, b) => a - b);
    const typical = lengths.length ? lengths[Math.floor(0.9 * (lengths.length - 1))] : 1;
    const scale = 30 / Math.max(typical, 1e-3);
    document.getElementById("quiver-scale").textContent = `${scale.toFixed(0)} (in image pixels)`;
    ctx.clearRect(0, 0, w, h); ctx.strokeStyle = "#ccd3dd"; ctx.strokeRect(0.5, 0.5, w - 1, h - 1);
    ctx.strokeStyle = colours.nominal; ctx.fillStyle = colours.nominal;
    const points = [];
    us.forEach((u, i) => {
      if (u === null || vs[i] === null || du[i] === null) return;
      const x = (u / size) * w, y = (vs[i] / size) * h;
      const x2 = x + (du[i] * scale * w) / size, y2 = y + (dv[i] * scale * h) / size;
      ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(x2, y2); ctx.stroke();
      ctx.beginPath(); ctx.arc(x, y, 2, 0, 2 * Math.PI); ctx.fill();
      points.push([x, y, i]);
    });
    canvas.onclick = (event) => {
      const r = canvas.getBoundingClientRect();
      const cx = ((event.clientX - r.left) * w) / r.width, cy = ((event.clientY - r.top) * h) / r.height;
      let best = null, bestD = 10 * 10;
      points.forEach(([x, y, i]) => { const d = (x - cx) ** 2 + (y - cy) ** 2; if (d < bestD) { bestD = d; best = i; } });
      const link = best === null ? null : reviewLink(best);
      if (link) location.href = link;
    };
    canvas.title = "click a point to open its pose";
  }

  function components() {
    const s = doc.structure.nominal;
    scatter(document.getElementById("components-plot"), s.factors.sol,
      ["x", "y", "z"].map((a) => ({ label: `${a} (mm)`, colour: colours[a], values: s.residuals[`${a}_mm`] })), "sol", "residual (mm)");
  }

  function verdict() {
    const u = doc.diagnosis.unexplained;
    const text = document.getElementById("unexplained-verdict");
    if (!u) { text.textContent = "No verdict: the detector's noise could not be measured from these data."; return null; }
    const p = u.p_value === null ? "–" : Number(u.p_value).toPrecision(2);
    const sizes = `the held-out residual of the extended model is ${num(u.test_rms_px)} px per image point, the detector's own noise ${num(u.noise_rms_px)} px (measured from the data: ${u.noise_from || "epipolar departures"})`;
    if (!u.significant) {
      text.textContent = `Nothing is left unexplained: ${sizes}; the noise explains it (p = ${p}).`;
    } else {
      const what = u.strongest_factor ? `What is left follows ${u.strongest_factor} most (rank correlation ${num(u.correlation)}).` : "What is left follows no single factor: an effect outside every form the diagnosis knows.";
      text.textContent = `Something is still unexplained: ${sizes}, more than the noise explains (p = ${p}). ${what}`;
    }
    text.className = u.significant ? "unexplained-yes" : "unexplained-no";
    return u.strongest_factor || "sol";
  }

  function unexplainedPlot(factor) {
    const s = doc.structure;
    const trend = (s.extended_trends || {})[factor];
    const comp = trend && trend.strongest[0] ? trend.strongest[0] : "residual_mm";
    scatter(document.getElementById("unexplained-plot"), s.extended.factors[factor],
      [{ label: `extended: ${comp}`, colour: colours.extended, values: s.extended.residuals[comp] }], factor, comp);
  }

  function separate() {
    const items = (doc.structure.separate || []).map((t) => el("li", {}, t));
    document.getElementById("separate").replaceChildren(...items);
  }

  function driven() {
    const s = doc.structure;
    const list = doc.diagnosis.findings.filter((f) => f.driver && s.nominal.factors[f.driver.factor]);
    document.getElementById("driven-card").hidden = list.length === 0;
    const holder = document.getElementById("driven-plots");
    holder.replaceChildren();
    list.forEach((f) => {
      const factor = f.driver.factor;
      const trend = (s.trends || {})[factor];
      const comp = trend && trend.strongest[0] ? trend.strongest[0] : "residual_mm";
      const title = el("h3", {}, `${label(f)} against ${factor}: ${comp}${encoderScale(f) ? " (an encoder scale error)" : ""}`);
      const plot = el("div", { class: "plot driven-plot" });
      holder.append(title, plot);
      scatter(plot, s.nominal.factors[factor],
        [{ label: "nominal", colour: colours.nominal, values: s.nominal.residuals[comp] },
         { label: "extended", colour: colours.extended, values: s.extended.residuals[comp] }], factor, comp);
    });
  }

  function trends() {
    const rows = Object.entries(doc.structure.trends || {}).map(([name, t]) =>
      el("tr", {}, el("td", {}, name), el("td", {}, t.strongest[0]), el("td", {}, num(t.strongest[1]))));
    document.querySelector("#trends tbody").replaceChildren(...rows);
  }

  function show() {
    document.getElementById("diagnosis").hidden = false;
    plots.forEach((u) => u.destroy()); plots = [];
    findings();
    if (!doc.structure || !doc.structure.nominal) { verdict(); return; }
    const factor = document.getElementById("factor"), comp = document.getElementById("component");
    factor.replaceChildren(...Object.keys(doc.structure.nominal.factors).map((k) => el("option", { value: k }, k)));
    comp.replaceChildren(...Object.keys(doc.structure.nominal.residuals).map((k) => el("option", { value: k }, k)));
    comp.value = "residual_mm";
    factorPlot(); quiver("left"); quiver("right"); components(); trends();
    const left = verdict(); separate(); driven();
    if (left) unexplainedPlot(left);
    window.__kvresPlots = plots;
  }

  async function open(id) {
    jobId = id;
    doc = await api(`/diagnoses/${id}`);
    const url = new URL(location.href); url.search = query({ job: id }); history.replaceState(null, "", url);
    show();
  }

  async function listJobs() {
    const jobs = await api("/jobs" + query({ kind: "diagnose", status: "succeeded" }));
    jobsSelect.replaceChildren(el("option", { value: "" }, "–"), ...jobs.map((j) => el("option", { value: j.id }, `job ${j.id} · dataset ${j.params.dataset_id}`)));
  }

  async function wait(id) {
    for (;;) {
      const job = await api(`/jobs/${id}`);
      statusText.textContent = `job ${id}: ${job.status}`;
      if (job.status === "succeeded") return true;
      if (["failed", "cancelled"].includes(job.status)) { toast(job.error || job.status); return false; }
      await new Promise((r) => setTimeout(r, 1000));
    }
  }

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const job = await api(`/datasets/${form.dataset_id.value}/diagnose`, { method: "POST", body: { model_set_id: Number(form.model_set_id.value) } });
    if (await wait(job.id)) { await listJobs(); await open(job.id); }
  });
  jobsSelect.addEventListener("change", () => jobsSelect.value && open(jobsSelect.value));
  document.getElementById("factor").addEventListener("change", factorPlot);
  document.getElementById("component").addEventListener("change", factorPlot);
  document.getElementById("quiver-extended").addEventListener("change", () => { quiver("left"); quiver("right"); });
  document.getElementById("save-extended").addEventListener("click", async () => {
    const out = await api(`/diagnoses/${jobId}/save`, { method: "POST", body: {} });
    document.getElementById("saved").textContent = `saved: arm model ${out.arm_model_id ?? "unchanged"}, model set ${out.model_set_id ?? "unchanged"}`;
  });

  listJobs();
  const wanted = new URLSearchParams(location.search).get("job");
  if (wanted) open(wanted);
})();
