/* Compare model sets: statistics per window and set, and the binned residual trend of each set. */
"use strict";
(() => {
  const { api, el, num, pct, query, showError } = KV;
  const form = document.getElementById("compare-form");
  const params = new URLSearchParams(location.search);
  const css = getComputedStyle(document.documentElement);
  const colour = (s) => css.getPropertyValue("--" + s).trim();

  // Offer only the model sets of the chosen dataset's rig.
  function limitModelSets() {
    const chosen = form.dataset_id.selectedOptions[0];
    const rig = chosen ? chosen.dataset.rig : null;
    for (const o of form.model_set_id.options) {
      o.hidden = rig !== null && o.dataset.rig !== rig;
      if (o.hidden) o.selected = false;
    }
  }

  function panel(p, spec) {
    const holder = el("div", { class: "plot" });
    const box = el("div", { class: "card panel", "data-model-set": p.model_set.id },
      el("h2", {}, el("span", {}, p.label), el("span", { class: "muted" }, "mean and p95 per bin")), holder);
    document.getElementById("compare-panels").append(box);
    // Drawn once every panel is in the grid, so each takes its column's width.
    return () => draw(p, spec, holder);
  }

  function draw(p, spec, holder) {
    const bins = p.bins.filter((b) => b.count > 0);
    const xs = bins.map((b) => (b.sol_min + b.sol_max) / 2);
    const top = Math.max(spec * 1.5, ...bins.map((b) => b.p95_mm ?? b.mean_mm ?? 0)) * 1.05;
    const opts = {
      width: holder.clientWidth || 460, height: 260, legend: { live: false },
      scales: { x: { time: false }, y: { range: [0, top] } },
      axes: [{ label: "sol (bin centre)", stroke: "#4a5566", grid: { stroke: "#eef1f5" } },
        { label: "residual (mm)", stroke: "#4a5566", grid: { stroke: "#eef1f5" } }],
      series: [{ label: "sol" },
        { label: "mean (mm)", stroke: colour("accent"), width: 2, points: { show: true, size: 6 } },
        { label: "p95 (mm)", stroke: "#8a94a6", dash: [4, 4], points: { show: true, size: 4 } },
        { label: `spec ${spec} mm`, stroke: colour("over"), dash: [6, 4], points: { show: false } }],
    };
    new uPlot(opts, [xs, bins.map((b) => b.mean_mm), bins.map((b) => b.p95_mm), xs.map(() => spec)], holder);
  }

  async function load() {
    const chosen = [...form.model_set_id.selectedOptions].map((o) => o.value);
    if (!chosen.length) return;
    const q = query({ model_set_id: chosen, sols_per_bin: form.sols_per_bin.value });
    try {
      const r = await api(`/datasets/${form.dataset_id.value}/compare${q}`);
      const ids = Object.fromEntries(r.panels.map((p) => [p.label, p.model_set.id]));
      const rows = [];
      for (const w of r.windows) for (const [name, per] of Object.entries(r.table)) {
        const s = per[w]; if (!s) continue;
        const cell = (v) => el("td", { class: "num" }, v);
        rows.push(el("tr", {}, el("td", {}, w), el("td", {}, name), cell(String(s.count)),
          cell(num(s.mean_mm)), cell(num(s.median_mm)), cell(num(s.std_mm)), cell(num(s.p95_mm)),
          el("td", { class: "num" + (s.frac_over_spec > 0 ? " over" : "") }, pct(s.frac_over_spec)),
          el("td", {}, el("a", { href: `/api/v1/model-sets/${ids[name]}/files/models.zip` }, "zip"))));
      }
      document.querySelector("#compare-table tbody").replaceChildren(...rows);
      document.getElementById("spec-mm").textContent = r.spec_mm;
      const first = form.model_set_id.querySelector(`option[value="${chosen[0]}"]`);
      document.getElementById("rows-note").textContent = `; ${r.rows} accepted detections of ${first ? first.textContent.split(" · ")[0] : "the first set"}`;
      const empty = document.getElementById("compare-empty");
      empty.hidden = rows.length > 0;
      empty.textContent = "No accepted detections to compare: run a detect job for the first model set, and review its detections.";
      document.getElementById("compare-panels").replaceChildren();
      if (rows.length) r.panels.map((p) => panel(p, r.spec_mm)).forEach((drawPanel) => drawPanel());
    } catch (error) { showError(error); }
  }

  form.dataset_id.addEventListener("change", limitModelSets);
  form.addEventListener("submit", (event) => {
    event.preventDefault();
    const url = new URL(location.href); url.search = query(KV.formParams(form)); history.replaceState(null, "", url);
    load();
  });
  if (params.get("dataset_id")) form.dataset_id.value = params.get("dataset_id");
  limitModelSets();
  const wanted = params.getAll("model_set_id");
  for (const o of form.model_set_id.options) if (!o.hidden) o.selected = wanted.includes(o.value);
  if (params.get("sols_per_bin")) form.sols_per_bin.value = params.get("sols_per_bin");
  if (wanted.length) load();
})();
