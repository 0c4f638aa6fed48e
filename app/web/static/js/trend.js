/* Residual trend (KVRes Figs. 5-12): residual length vs sol, one uPlot panel per model set,
   points coloured by consensus state (a ring marks the automatically rejected), the 10 mm spec
   line; click a point to open its pose. A panel of more points than the server sends raw comes
   binned by sol (the least-greatest range and the mean of each bin): drag across sols to ask
   for that range, down to the raw points. */
"use strict";
(() => {
  const { api, el, num, pct, query, formParams, fillForm } = KV;
  const form = document.getElementById("trend-filters");
  const STATES = ["unreviewed", "pending", "agreed_found", "agreed_not_found", "unsure", "disputed",
    "adjudicated_found", "adjudicated_not_found", "hidden"];
  const css = getComputedStyle(document.documentElement);
  const colour = (s) => css.getPropertyValue("--" + s).trim();
  const plots = [];

  fillForm(form, new URLSearchParams(location.search));

  async function defaultModelSets(p) {
    const s = await api("/summary");
    return [...new Set(s.pairs.filter((x) => !p.dataset_id || String(x.dataset_id) === p.dataset_id).map((x) => String(x.model_set_id)))];
  }

  function panel(data, spec) {
    if (data.binned) return binnedPanel(data, spec);
    const pts = data.points;
    const xs = pts.map((p) => p.sol);
    const series = [...STATES.map((s) => pts.map((p) => (p.state === s ? p.residual_mm : null))),
      pts.map((p) => (p.auto_rejected ? p.residual_mm : null))];
    const box = el("div", { class: "card panel", "data-model-set": data.model_set.id });
    const s = data.summary;
    box.append(
      el("h2", {}, el("span", {}, `${data.model_set.name} v${data.model_set.version}`), el("span", { class: "muted" }, `rig ${data.model_set.rig || data.model_set.rig_id}`)),
      el("div", { class: "stats" },
        el("span", {}, "n ", el("b", {}, s.count)), el("span", {}, "mean ", el("b", {}, num(s.mean_mm) + " mm")),
        el("span", {}, "median ", el("b", {}, num(s.median_mm) + " mm")),
        el("span", {}, "p95 ", el("b", {}, num(s.p95_mm) + " mm")),
        el("span", { class: s.frac_over_spec > 0 ? "over" : "" }, "over spec ", el("b", {}, pct(s.frac_over_spec)))));
    const holder = el("div", { class: "plot" });
    box.append(holder);
    document.getElementById("panels").append(box);
    return () => draw(data, spec, box, holder, pts, xs, series);
  }

  function header(data) {
    const s = data.summary;
    return [el("h2", {}, el("span", {}, `${data.model_set.name} v${data.model_set.version}`), el("span", { class: "muted" }, `rig ${data.model_set.rig || data.model_set.rig_id}`)),
      el("div", { class: "stats" },
        el("span", {}, "n ", el("b", {}, s.count)), el("span", {}, "mean ", el("b", {}, num(s.mean_mm) + " mm")),
        el("span", {}, "median ", el("b", {}, num(s.median_mm) + " mm")),
        el("span", {}, "p95 ", el("b", {}, num(s.p95_mm) + " mm")),
        el("span", { class: s.frac_over_spec > 0 ? "over" : "" }, "over spec ", el("b", {}, pct(s.frac_over_spec))))];
  }

  function specLine(u, spec) {
    const y = u.valToPos(spec, "y", true);
    const { ctx } = u; ctx.save(); ctx.strokeStyle = colour("over"); ctx.setLineDash([6, 4]); ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.moveTo(u.bbox.left, y); ctx.lineTo(u.bbox.left + u.bbox.width, y); ctx.stroke();
    ctx.fillStyle = colour("over"); ctx.font = "11px sans-serif"; ctx.textAlign = "right"; ctx.fillText(`spec ${spec} mm`, u.bbox.left + u.bbox.width - 6, y - 5); ctx.restore();
  }

  // Ask for the sol range dragged across (every panel), so a binned panel shows more detail.
  function zoomTo(lo, hi) {
    form.sol_min.value = String(Math.max(0, Math.floor(lo)));
    form.sol_max.value = String(Math.ceil(hi));
    const url = new URL(location.href); url.search = query(formParams(form)); history.replaceState(null, "", url);
    load();
  }

  function binnedPanel(data, spec) {
    const bins = data.bins;
    const box = el("div", { class: "card panel", "data-model-set": data.model_set.id, "data-binned": "true" });
    box.append(...header(data), el("p", { class: "muted binned-note" },
      `${data.summary.count} points in ${bins.length} bins of sols: drag across sols to zoom in to the points.`));
    const holder = el("div", { class: "plot" });
    box.append(holder);
    document.getElementById("panels").append(box);
    const xs = bins.map((b) => (b.sol_min + b.sol_max) / 2);
    return () => {
      const ymax = Math.max(spec * 1.5, ...bins.map((b) => b.max_mm)) * 1.05;
      const opts = {
        width: holder.clientWidth, height: 300,
        scales: { x: { time: false }, y: { range: [0, ymax] } },
        legend: { show: false },
        cursor: { drag: { x: true, y: false, setScale: false }, points: { show: false } },
        axes: [{ label: "sol", stroke: "#4a5566", grid: { stroke: "#eef1f5" } },
          { label: "residual (mm)", stroke: "#4a5566", grid: { stroke: "#eef1f5" } }],
        series: [{}, { label: "mean", stroke: colour("pending"), paths: () => null,
          points: { show: true, size: 5, stroke: colour("pending"), fill: colour("pending") } }],
        hooks: {
          draw: [(u) => {
            const { ctx } = u; ctx.save(); ctx.strokeStyle = colour("unreviewed"); ctx.lineWidth = 1;
            bins.forEach((b, i) => {
              const x = u.valToPos(xs[i], "x", true);
              ctx.beginPath(); ctx.moveTo(x, u.valToPos(b.min_mm, "y", true)); ctx.lineTo(x, u.valToPos(b.max_mm, "y", true)); ctx.stroke();
            });
            ctx.restore(); specLine(u, spec);
          }],
          setSelect: [(u) => {
            if (u.select.width < 2) return;
            zoomTo(u.posToVal(u.select.left, "x"), u.posToVal(u.select.left + u.select.width, "x"));
          }],
        },
      };
      const u = new uPlot(opts, [xs, bins.map((b) => b.mean_mm)], holder);
      u.over.title = "drag across sols to zoom in to the points";
      plots.push(u);
      window.__kvresPlots = plots;
    };
  }

  function draw(data, spec, box, holder, pts, xs, series) {
    const ymax = Math.max(spec * 1.5, ...pts.map((p) => p.residual_mm)) * 1.05;
    const opts = {
      width: holder.clientWidth, height: 300,
      // A little room either side so the first and last sols' points are not cut in half.
      scales: { x: { time: false, range: (u, lo, hi) => { const pad = Math.max(5, 0.03 * (hi - lo)); return [Math.max(0, lo - pad), hi + pad]; } },
        y: { range: [0, ymax] } },
      legend: { show: false },
      cursor: { drag: { x: true, y: false }, points: { show: false } },
      axes: [{ label: "sol", stroke: "#4a5566", grid: { stroke: "#eef1f5" } },
        { label: "residual (mm)", stroke: "#4a5566", grid: { stroke: "#eef1f5" } }],
      series: [{}, ...STATES.map((st) => ({ label: st, stroke: colour(st), fill: colour(st), paths: () => null,
        points: { show: true, size: 7, stroke: colour(st), fill: colour(st) } })),
      { label: "auto_rejected", stroke: colour("auto_rejected"), paths: () => null,
        points: { show: true, size: 13, width: 1.5, stroke: colour("auto_rejected"), fill: "rgba(0,0,0,0)" } }],
      hooks: { draw: [(u) => {
        const y = u.valToPos(spec, "y", true);
        const { ctx } = u; ctx.save(); ctx.strokeStyle = colour("over"); ctx.setLineDash([6, 4]); ctx.lineWidth = 1.5;
        ctx.beginPath(); ctx.moveTo(u.bbox.left, y); ctx.lineTo(u.bbox.left + u.bbox.width, y); ctx.stroke();
        ctx.fillStyle = colour("over"); ctx.font = "11px sans-serif"; ctx.textAlign = "right"; ctx.fillText(`spec ${spec} mm`, u.bbox.left + u.bbox.width - 6, y - 5); ctx.restore();
      }] },
    };
    const u = new uPlot(opts, [xs, ...series], holder);
    u.over.addEventListener("click", (event) => {
      const rect = u.over.getBoundingClientRect();
      const cx = event.clientX - rect.left, cy = event.clientY - rect.top;
      let best = null, bestD = 12 * 12;
      pts.forEach((p) => {
        const dx = u.valToPos(p.sol, "x") - cx, dy = u.valToPos(p.residual_mm, "y") - cy;
        const d2 = dx * dx + dy * dy;
        if (d2 < bestD) { bestD = d2; best = p; }
      });
      if (best) location.href = KV.reviewLink(best.detection_id, { model_set_id: data.model_set.id, dataset_id: form.dataset_id.value, from: "trend" });
    });
    u.over.title = "click a point to open its pose";
    plots.push(u);
    window.__kvresPlots = plots;
  }

  async function load() {
    const p = formParams(form);
    if (!p.model_set_id.length) p.model_set_id = await defaultModelSets(p);
    document.getElementById("panels").replaceChildren();
    plots.length = 0;
    const empty = document.getElementById("trend-empty");
    if (!p.model_set_id.length) {
      empty.textContent = "No residuals yet: run a detect job for a dataset and model set from the dashboard.";
      empty.hidden = false; return;
    }
    empty.textContent = "No residuals for these filters.";
    const trend = await api("/trend" + query(p));
    const drawers = trend.panels.map((d) => panel(d, trend.spec_mm));
    drawers.forEach((f) => f());
    document.getElementById("trend-empty").hidden = trend.panels.some((d) => d.points.length || d.bins.length);
    document.dispatchEvent(new CustomEvent("kvres:trend-loaded", { detail: { params: p } }));
  }

  form.addEventListener("submit", (event) => {
    event.preventDefault();
    const url = new URL(location.href); url.search = query(formParams(form)); history.replaceState(null, "", url);
    load();
  });
  load();
})();
