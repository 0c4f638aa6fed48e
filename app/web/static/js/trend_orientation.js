/* The trend page's second panel per model set: the orientation residual (angle between the
   measured and the kinematic plate normal) against sol, with the orientation spec line (5
   degrees by default). Added under each residual panel when trend.js announces its panels
   ("kvres:trend-loaded"); click a point to open its pose. */
"use strict";
(() => {
  const { api, el, num, pct, query } = KV;
  const css = getComputedStyle(document.documentElement);
  const colour = (s) => css.getPropertyValue("--" + s).trim();
  const plots = [];
  window.__kvresOrientationPlots = plots;

  function draw(box, panel, spec, params) {
    const pts = panel.points;
    const xs = pts.map((p) => p.sol);
    const seen = pts.map((p) => (p.observable ? p.angle_deg : null));
    const unseen = pts.map((p) => (p.observable ? null : p.angle_deg));
    const s = panel.summary;
    const holder = el("div", { class: "plot orientation-plot" });
    box.append(
      el("div", { class: "stats orientation-stats" },
        el("span", {}, "orientation: n ", el("b", {}, s.measured)),
        el("span", {}, "median ", el("b", {}, s.median_deg === null ? "–" : num(s.median_deg, 2) + "°")),
        el("span", { class: s.frac_over_spec > 0 ? "over" : "" }, `over ${spec}° `, el("b", {}, s.frac_over_spec === null ? "–" : pct(s.frac_over_spec)))),
      holder);
    const ymax = Math.max(spec * 1.5, ...pts.map((p) => p.angle_deg || 0)) * 1.05;
    const opts = {
      width: holder.clientWidth || 600, height: 200,
      scales: { x: { time: false, range: (u, lo, hi) => { const pad = Math.max(5, 0.03 * (hi - lo)); return [Math.max(0, lo - pad), hi + pad]; } },
        y: { range: [0, ymax] } },
      legend: { show: false },
      cursor: { points: { show: false } },
      axes: [{ label: "sol", stroke: "#4a5566", grid: { stroke: "#eef1f5" } },
        { label: "orientation residual (deg)", stroke: "#4a5566", grid: { stroke: "#eef1f5" } }],
      series: [{},
        { label: "observable", stroke: colour("found"), fill: colour("found"), paths: () => null, points: { show: true, size: 6 } },
        { label: "not observable", stroke: colour("hidden"), fill: colour("hidden"), paths: () => null, points: { show: true, size: 5 } }],
      hooks: { draw: [(u) => {
        const y = u.valToPos(spec, "y", true);
        const { ctx } = u; ctx.save(); ctx.strokeStyle = colour("over"); ctx.setLineDash([6, 4]); ctx.lineWidth = 1.5;
        ctx.beginPath(); ctx.moveTo(u.bbox.left, y); ctx.lineTo(u.bbox.left + u.bbox.width, y); ctx.stroke();
        ctx.fillStyle = colour("over"); ctx.font = "11px sans-serif"; ctx.textAlign = "right";
        ctx.fillText(`spec ${spec}°`, u.bbox.left + u.bbox.width - 6, y - 5); ctx.restore();
      }] },
    };
    const u = new uPlot(opts, [xs, seen, unseen], holder);
    u.over.addEventListener("click", (event) => {
      const rect = u.over.getBoundingClientRect();
      const cx = event.clientX - rect.left, cy = event.clientY - rect.top;
      let best = null, bestD = 12 * 12;
      pts.forEach((p) => {
        const dx = u.valToPos(p.sol, "x") - cx, dy = u.valToPos(p.angle_deg, "y") - cy;
        if (dx * dx + dy * dy < bestD) { bestD = dx * dx + dy * dy; best = p; }
      });
      if (best) location.href = "/review" + query({ detection: best.detection_id, queue: "", mine_unreviewed: "", model_set_id: panel.model_set_id, dataset_id: params.dataset_id || "" });
    });
    u.orientationSpec = spec;
    u.modelSetId = panel.model_set_id;
    plots.push(u);
  }

  document.addEventListener("kvres:trend-loaded", async (event) => {
    const p = event.detail.params;
    plots.length = 0;
    const boxes = [...document.querySelectorAll("#panels .panel[data-model-set]")];
    if (!boxes.length) return;
    const ids = boxes.map((b) => b.dataset.modelSet);
    const trend = await api("/trend/orientation" + query({ model_set_id: ids, dataset_id: p.dataset_id || "", resolution: p.resolution || "", sol_min: p.sol_min || "", sol_max: p.sol_max || "" }));
    for (const panel of trend.panels) {
      const box = boxes.find((b) => b.dataset.modelSet === String(panel.model_set_id));
      if (box && panel.points.length) draw(box, panel, trend.spec_deg, p);
    }
    document.dispatchEvent(new CustomEvent("kvres:orientation-drawn"));
  });
})();
