/* Review queue: the queue (most suspect first, paged), a stereo pair with the predicted and
   detected templates, zoom and pan in step, metrics against their thresholds, the residual,
   verdicts with shortcuts, undo, and the detection's history.

   A verdict always applies to the pose on screen: a pose's detection, overlays and both images
   are fetched together (the next poses ahead of time), the images are shown first and the
   overlays drawn on them after, and verdict keys are ignored while a pose is loading.

   Overlay geometry: an image position (sample u, line v) has integer values at pixel centres,
   so it is drawn at (u + 0.5, v + 0.5) in the SVG's image coordinates; the zoom group maps
   image coordinates p to view coordinates t + z * p (its data-zoom, data-tx, data-ty). */
"use strict";
(() => {
  const { api, el, num, pill, query, fillForm, toast } = KV;
  const SVG = "http://www.w3.org/2000/svg";
  const BLANK = "data:image/svg+xml," + encodeURIComponent('<svg xmlns="http://www.w3.org/2000/svg" width="1" height="1"/>');
  const PAGE = Math.min(1000, Math.max(1, Number(new URLSearchParams(location.search).get("page_size")) || 100));
  const PRELOAD = 2;
  const FOCUS_ZOOM = 4;
  const form = document.getElementById("queue-filters");
  const viewer = document.getElementById("viewer");
  const views = [...document.querySelectorAll("svg.cam-view")];
  const $ = (id) => document.getElementById(id);
  const me = ($("username") || {}).textContent || "";
  const state = {
    filters: {}, total: 0, rows: [], cursor: null, more: null, saving: new Set(), index: -1, shown: null, seq: 0,
    cache: new Map(), undo: [], redo: [], recent: -1, view: { z: 1, cx: 0, cy: 0 }, size: [1024, 1024], overlays: true,
  };
  /* Drawers of the overlay layer, each (layer, overlay, detection, side); another may be added. */
  const overlayDrawers = [drawTemplates];

  function svg(tag, attrs) {
    const node = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    return node;
  }

  // --- filters -----------------------------------------------------------------------------
  const known = new Set((form.dataset.metrics || "").split(" ").filter(Boolean));
  const isMetric = (name) => known.has(name) || known.has(name.replace(/_(left|right)$/, "")) || name === "acceptance_margin";

  function readFilters() {
    const out = {};
    for (const field of form.elements) {
      if (!field.name) continue;
      out[field.name] = field.type === "checkbox" ? (field.checked ? "true" : "false") : field.value.trim();
    }
    return out;
  }

  // The rule a filter breaks, as [field name, message], or null: the same rules as the server's.
  function filterProblem(f) {
    for (const [low, high, label] of [["sol_min", "sol_max", "sol"], ["residual_min_mm", "residual_max_mm", "residual"]]) {
      for (const name of [low, high]) {
        if (f[name] !== "" && !(Number(f[name]) >= 0)) return [name, `${label} bounds must be numbers ≥ 0, got ${f[name]}`];
      }
      if (f[low] !== "" && f[high] !== "" && Number(f[low]) > Number(f[high])) return [low, `the ${label} range is inverted: from ${f[low]} to ${f[high]}`];
    }
    for (const name of ["sol_min", "sol_max"]) if (f[name] !== "" && !Number.isInteger(Number(f[name]))) return [name, `sols are whole numbers, got ${f[name]}`];
    if (f.metric) {
      const m = f.metric.match(/^([A-Za-z0-9_]+):([^:]*):([^:]*)$/);
      if (!m) return ["metric", `a metric range reads name:low:high (either bound may be empty), got ${f.metric}`];
      if (!isMetric(m[1])) return ["metric", `unknown metric ${m[1]}; known: ${[...known].join(", ")}`];
      for (const b of [m[2], m[3]]) if (b !== "" && !Number.isFinite(Number(b))) return ["metric", `metric bounds must be numbers, got ${b}`];
      if (m[2] !== "" && m[3] !== "" && Number(m[2]) > Number(m[3])) return ["metric", `the ${m[1]} range is inverted: from ${m[2]} to ${m[3]}`];
    }
    return null;
  }

  function showFilterError(problem) {
    for (const field of form.elements) field.removeAttribute("aria-invalid");
    $("filter-error").hidden = !problem;
    if (!problem) return;
    const [name, message] = problem;
    if (name && form.elements[name]) form.elements[name].setAttribute("aria-invalid", "true");
    $("filter-error").textContent = message;
  }

  function pageUrl(extra = {}) {
    const url = new URL(location.href);
    url.search = query({ ...state.filters, ...extra });
    return url;
  }

  // --- the queue (paged) -------------------------------------------------------------------
  // The list is a snapshot in the order it was first given: judged rows stay in it (marked), so
  // J/K and "n of N" keep their meaning, and a verdict changes its row in place (no reload).
  // Pages follow the server's cursor (X-Next-Cursor: the rank of the last row listed), so rows
  // that verdicts take out of the server's queue shift nothing; rows listed already are skipped.
  function loadMore() {
    if (!state.more) {
      state.more = (async () => {
        if (state.rows.length && !state.cursor) return 0; // the end was reached
        await Promise.allSettled([...state.saving]); // the server's queue reflects every verdict
        for (;;) {
          let total = null;
          let next = null;
          const page = { ...state.filters, limit: PAGE, ...(state.cursor ? { cursor: state.cursor } : {}) };
          const rows = await api("/detections" + query(page), {
            onResponse: (r) => { total = r.headers.get("X-Total-Count"); next = r.headers.get("X-Next-Cursor"); },
          });
          const listed = new Set(state.rows.map((r) => r.id));
          const fresh = rows.filter((r) => !listed.has(r.id));
          if (!state.rows.length) state.total = Number(total);
          state.rows.push(...fresh);
          state.cursor = next;
          if (!next) state.total = state.rows.length; // the end
          if (fresh.length || !next) { renderQueue(); return fresh.length; }
        }
      })().finally(() => { state.more = null; });
    }
    return state.more;
  }

  async function ensureRow(i) {
    while (i >= state.rows.length && state.rows.length < state.total) {
      if (!(await loadMore())) break;
    }
    return state.rows[i];
  }

  async function loadQueue() {
    state.rows = []; state.total = 0; state.more = null; state.cursor = null;
    try {
      await loadMore();
      showFilterError(null);
    } catch (error) {
      showFilterError([null, error.message]);
      throw error;
    }
    return state.rows;
  }

  const judged = (row) => Boolean(row && row.my_verdict);

  function identity(d) {
    return [d.rig, d.model_set && `${d.model_set} v${d.model_set_version}`, d.resolution].filter(Boolean).join(" · ");
  }

  function renderQueue() {
    const list = $("queue-list");
    const current = state.shown ? state.shown.d.id : null;
    list.replaceChildren(...state.rows.map((d, i) => {
      if (!d) return null;
      const r = d.residual ? d.residual.residual_mm : null;
      const cls = [d.id === current && state.index === i ? "current" : "", judged(d) ? "judged" : ""].join(" ");
      return el("li", { "data-id": d.id, "data-index": i, class: cls, onclick: () => open(d.id, i) },
        el("span", {}, `sol ${d.sol} · ${d.pose_key}`),
        el("span", { class: r !== null && r > 10 ? "over" : "" }, r === null ? "–" : num(r, 1) + " mm"),
        el("span", { class: "ident" }, identity(d)),
        el("span", { class: "why" }, `${i + 1}. ${d.queue_reason || d.auto_verdict || ""}`,
          judged(d) ? el("b", { class: "mark " + d.my_verdict }, ` ✓ ${d.my_verdict.replace("_", " ")}`) : null));
    }).filter(Boolean));
    $("queue-more").hidden = state.rows.length >= state.total;
    $("queue-more").textContent = `load more (${state.rows.length} of ${state.total} listed)`;
    renderProgress();
    const cur = list.querySelector("li.current");
    if (cur) cur.scrollIntoView({ block: "nearest" });
  }

  function renderProgress() {
    const n = state.rows.filter(judged).length;
    $("queue-count").textContent = state.total;
    $("queue-position").textContent = state.index >= 0 ? `${state.index + 1} of ${state.total}` : state.shown ? "not in this queue" : `0 of ${state.total}`;
    const bar = $("queue-progress");
    bar.querySelector("i").style.width = state.total ? `${(100 * n) / state.total}%` : "0";
    bar.querySelector("span").textContent = `${n} of ${state.total} judged by you`;
  }

  $("queue-more").onclick = () => loadMore().catch(KV.showError);
  document.querySelector(".sidebar").addEventListener("scroll", (event) => {
    const s = event.currentTarget;
    if (s.scrollTop + s.clientHeight > s.scrollHeight - 200 && state.rows.length < state.total) {
      loadMore().catch(KV.showError);
    }
  });

  // --- view transform: both cameras in step, about their own fiducial ----------------------
  const sideOf = (v) => v.dataset.side;

  function fiducialCentre(side) {
    const d = state.shown && state.shown.d;
    return d ? d["detected_" + side] || d["predicted_" + side] : null;
  }

  // The view state is shared: zoom z and the offset (cx, cy) of the view centre from the fiducial.
  function transformOf(side) {
    const { z, cx, cy } = state.view; const [w, h] = state.size;
    if (z <= 1) return { z: 1, tx: 0, ty: 0 };
    const c = fiducialCentre(side) || [w / 2 - 0.5, h / 2 - 0.5];
    return { z, tx: w / 2 - z * (c[0] + 0.5 + cx), ty: h / 2 - z * (c[1] + 0.5 + cy) };
  }

  function applyView() {
    for (const v of views) {
      const { z, tx, ty } = transformOf(sideOf(v));
      const g = v.querySelector("g.zoom");
      g.setAttribute("transform", `translate(${tx} ${ty}) scale(${z})`);
      g.dataset.zoom = z; g.dataset.tx = tx; g.dataset.ty = ty;
      for (const m of v.querySelectorAll(".marker-dot")) m.setAttribute("r", 3 / z);
      for (const m of v.querySelectorAll(".marker-cross")) m.setAttribute("d", cross(+m.dataset.x, +m.dataset.y, 8 / z));
    }
  }

  // Zoom by factor keeping the image point under (sx, sy) of one view in place (and in step).
  function zoomAt(side, factor, sx, sy) {
    const t = transformOf(side); const [w, h] = state.size;
    const px = (sx - t.tx) / t.z, py = (sy - t.ty) / t.z;
    const z = Math.min(64, Math.max(1, t.z * factor));
    if (z <= 1) { state.view = { z: 1, cx: 0, cy: 0 }; return; }
    const c = fiducialCentre(side) || [w / 2 - 0.5, h / 2 - 0.5];
    state.view = { z, cx: (w / 2 - (sx - z * px)) / z - c[0] - 0.5, cy: (h / 2 - (sy - z * py)) / z - c[1] - 0.5 };
  }

  function zoomBoth(factor) {
    const z = Math.min(64, Math.max(1, state.view.z * factor));
    state.view = z <= 1 ? { z: 1, cx: 0, cy: 0 } : { ...state.view, z };
    applyView();
  }
  function fitBoth() { state.view = { z: 1, cx: 0, cy: 0 }; applyView(); }
  function focusBoth(z = FOCUS_ZOOM) { state.view = { z, cx: 0, cy: 0 }; applyView(); }

  function toView(svgEl, event) {
    const m = svgEl.getScreenCTM().inverse();
    return [m.a * event.clientX + m.c * event.clientY + m.e, m.b * event.clientX + m.d * event.clientY + m.f];
  }

  for (const v of views) {
    const side = sideOf(v);
    v.addEventListener("wheel", (event) => {
      event.preventDefault();
      const [sx, sy] = toView(v, event);
      zoomAt(side, event.deltaY < 0 ? 1.25 : 0.8, sx, sy); applyView();
    }, { passive: false });
    v.addEventListener("pointerdown", (event) => {
      const start = toView(v, event); const v0 = { ...state.view };
      v.classList.add("dragging"); v.setPointerCapture(event.pointerId);
      const move = (e) => {
        if (v0.z <= 1) return;
        const p = toView(v, e);
        state.view = { z: v0.z, cx: v0.cx - (p[0] - start[0]) / v0.z, cy: v0.cy - (p[1] - start[1]) / v0.z };
        applyView();
      };
      const up = () => { v.classList.remove("dragging"); v.removeEventListener("pointermove", move); v.removeEventListener("pointerup", up); };
      v.addEventListener("pointermove", move); v.addEventListener("pointerup", up);
    });
    v.addEventListener("dblclick", () => focusBoth());
  }
  $("zoom-in").onclick = () => zoomBoth(1.5);
  $("zoom-out").onclick = () => zoomBoth(1 / 1.5);
  $("zoom-reset").onclick = fitBoth;
  $("zoom-focus").onclick = () => focusBoth();
  const toggle = $("toggle-overlays");
  toggle.onchange = () => setOverlays(toggle.checked);
  function setOverlays(on) {
    state.overlays = on; toggle.checked = on;
    for (const g of document.querySelectorAll("g.overlay")) g.classList.toggle("off", !on);
  }

  // --- loading a pose: detection, overlays, history and both images, all or nothing ---------
  async function imageUrl(d, side) {
    const response = await fetch(`/api/v1/poses/${d.pose_id}/images/${side}`, { credentials: "same-origin" });
    if (!response.ok) return null;
    return URL.createObjectURL(await response.blob());
  }

  function fetchPose(id) {
    if (!state.cache.has(id)) {
      const loading = (async () => {
        // A verdict on this pose still on its way: read the pose once it is stored.
        await Promise.allSettled([...state.saving].filter((x) => x.detectionId === id));
        const [d, overlays, history] = await Promise.all([
          api(`/detections/${id}`), api(`/detections/${id}/overlays`), api(`/detections/${id}/reviews/history`)]);
        const [left, right] = await Promise.all([imageUrl(d, "left"), imageUrl(d, "right")]);
        return { d, overlays, history, images: { left, right } };
      })();
      loading.catch(() => state.cache.delete(id));
      state.cache.set(id, loading);
    }
    return state.cache.get(id);
  }

  function forget(id) {
    const loading = state.cache.get(id);
    state.cache.delete(id);
    if (loading) loading.then((p) => { if (!state.shown || state.shown !== p) Object.values(p.images).forEach((u) => u && URL.revokeObjectURL(u)); }, () => {});
  }

  function preload() {
    if (state.index < 0) return;
    const keep = new Set();
    for (let i = Math.max(0, state.index - 1); i <= state.index + PRELOAD && i < state.total; i++) {
      const row = state.rows[i];
      if (row) { keep.add(row.id); if (i > state.index) fetchPose(row.id).catch(() => {}); }
      else if (i > state.index) ensureRow(i).then((r) => r && fetchPose(r.id).catch(() => {})).catch(() => {});
    }
    for (const id of [...state.cache.keys()]) if (!keep.has(id) && state.shown && id !== state.shown.d.id) forget(id);
  }

  function setImage(image, href) {
    return new Promise((resolve) => {
      if (image.getAttribute("href") === href) return resolve();
      image.addEventListener("load", resolve, { once: true });
      image.addEventListener("error", resolve, { once: true });
      image.setAttribute("href", href);
    });
  }

  function setLoading(text) {
    viewer.dataset.state = "loading";
    for (const layer of document.querySelectorAll("g.overlay")) layer.replaceChildren();
    $("loading").textContent = text;
    $("loading").hidden = false;
    setVerdictsEnabled(false);
  }

  function setVerdictsEnabled(on) {
    for (const b of document.querySelectorAll("button.verdict")) b.disabled = !on;
  }

  async function open(id, index, { context = "" } = {}) {
    const seq = ++state.seq;
    const row = index >= 0 ? state.rows[index] : null;
    setLoading(row ? `loading sol ${row.sol} · ${row.pose_key}…` : "loading…");
    let pose;
    try {
      pose = await fetchPose(id);
    } catch (error) {
      if (seq === state.seq) { $("loading").textContent = "could not load this pose"; KV.showError(error); }
      return;
    }
    if (seq !== state.seq) return; // another pose was asked for meanwhile
    state.size = pose.overlays.left.image_size;
    for (const side of ["left", "right"]) {
      const v = $("view-" + side); const [w, h] = pose.overlays[side].image_size;
      v.setAttribute("viewBox", `0 0 ${w} ${h}`); v.dataset.width = w; v.dataset.height = h;
      const image = v.querySelector("image.frame");
      image.setAttribute("width", w); image.setAttribute("height", h);
    }
    await Promise.all(["left", "right"].map((side) => setImage($("view-" + side).querySelector("image.frame"), pose.images[side] || BLANK)));
    if (seq !== state.seq) return;
    show(pose, index, context);
    preload();
  }

  function show(pose, index, context) {
    const d = pose.d;
    state.shown = pose; state.index = index;
    if (index >= 0 && state.rows[index]) state.rows[index] = { ...state.rows[index], my_verdict: d.my_verdict };
    viewer.dataset.detection = d.id;
    for (const side of ["left", "right"]) drawCamera(side, pose);
    focusBoth();
    renderTitle(d, index, context);
    renderDetails(d);
    document.dispatchEvent(new CustomEvent("kvres:detection-opened", { detail: { id: d.id } }));
    renderHistory(d, pose.history);
    const mine = (d.reviews || []).find((r) => r.reviewer === me);
    $("comment").value = mine ? mine.comment : "";
    $("loading").hidden = true;
    viewer.dataset.state = "ready";
    setVerdictsEnabled(true);
    renderQueue();
    history.replaceState(null, "", pageUrl({ detection: d.id }));
  }

  function clearViewer(title, sub) {
    state.seq++; state.shown = null; state.index = -1;
    viewer.dataset.state = "empty";
    delete viewer.dataset.detection;
    for (const v of views) {
      v.querySelector("image.frame").setAttribute("href", BLANK);
      v.querySelector("g.overlay").replaceChildren();
    }
    for (const side of ["left", "right"]) $("cap-" + side).textContent = "";
    $("loading").hidden = true;
    setVerdictsEnabled(false);
    $("pose-title").textContent = title;
    $("pose-sub").textContent = sub;
    $("pose-context").hidden = true;
    for (const id of ["key-table", "residual-table", "metrics-table"]) $(id).tBodies[0].replaceChildren();
    for (const id of ["rejected-by", "reviews", "history"]) $(id).replaceChildren();
    $("my-verdict").textContent = "";
    renderQueue();
  }

  // --- drawing -----------------------------------------------------------------------------
  const cross = (x, y, r) => `M${x - r} ${y}H${x + r}M${x} ${y - r}V${y + r}`;

  function drawTemplate(layer, kind, t) {
    if (!t) return;
    const g = svg("g", { class: kind, "data-kind": kind });
    for (const ring of t.rings) {
      g.append(svg("polygon", { class: "ring", points: ring.map(([u, v]) => `${u + 0.5},${v + 0.5}`).join(" ") }));
    }
    const [u, v] = t.centre;
    g.append(svg("circle", { class: "marker marker-dot", cx: u + 0.5, cy: v + 0.5, r: 4, "data-u": u, "data-v": v }));
    g.append(svg("path", { class: "marker marker-cross", "data-x": u + 0.5, "data-y": v + 0.5, d: cross(u + 0.5, v + 0.5, 9) }));
    layer.append(g);
  }

  function drawTemplates(layer, overlay) {
    drawTemplate(layer, "predicted", overlay.predicted);
    drawTemplate(layer, "detected", overlay.detected);
  }

  function drawCamera(side, pose) {
    const overlay = pose.overlays[side];
    const layer = $("view-" + side).querySelector("g.overlay");
    layer.replaceChildren();
    layer.dataset.detection = pose.d.id;
    for (const draw of overlayDrawers) draw(layer, overlay, pose.d, side);
    layer.classList.toggle("off", !state.overlays);
    const shift = overlay.predicted && overlay.detected
      ? `shift ${num(overlay.detected.centre[0] - overlay.predicted.centre[0], 2)}, ${num(overlay.detected.centre[1] - overlay.predicted.centre[1], 2)} px` : "";
    const missing = pose.images[side] ? "" : "image not available";
    $("cap-" + side).textContent = [shift, overlay.note, missing].filter(Boolean).join(" · ");
  }

  function kvRows(pairs) {
    return pairs.map(([k, v, cls]) => el("tr", {}, el("td", {}, k), el("td", { class: "num " + (cls || "") }, v)));
  }

  function renderTitle(d, index, context) {
    $("pose-title").textContent = `Sol ${d.sol} · ${d.pose_key} · ${d.rig || "rig ?"} · ${d.model_set || "model set ?"}`;
    $("pose-sub").replaceChildren(
      `${d.dataset} · model set ${d.model_set} v${d.model_set_version} · ${d.resolution} resolution · data set ${d.data_set || "–"} · detection ${d.id} · `,
      pill(d.auto_verdict || "not detected", d.auto_verdict || "rejected"), " ",
      pill(d.consensus.replaceAll("_", " "), d.consensus),
      d.queue_reason ? ` ${d.queue_reason}` : "");
    const box = $("pose-context");
    const notes = [];
    if (context) notes.push(`opened from the ${context} page`);
    if (index < 0) notes.push("this pose is not in the queue of these filters");
    box.replaceChildren(notes.join(" · "), index < 0 ? el("a", { href: "#", id: "back-to-queue", onclick: (e) => { e.preventDefault(); backToQueue(); } }, " · back to the queue") : "");
    box.hidden = notes.length === 0;
  }

  function fmt(v) {
    return typeof v === "number" ? num(v, 3) : v === undefined || v === null ? "–" : String(v);
  }

  function metricRows(d) {
    const byName = {};
    for (const c of d.checks || []) (byName[c.name] = byName[c.name] || {})[c.side] = c;
    const cell = (c) => (c ? el("td", { class: "num" + (c.passes ? "" : " fail"), title: c.passes ? "passes" : "fails the threshold" }, (c.passes ? "" : "✗ ") + fmt(c.value)) : el("td", { class: "num" }, "–"));
    const label = (name) => el("td", { title: name }, name.replace(/_(px|mm|deg|rad|m)$/, " ($1)").replace(/_/g, " "));
    const rows = Object.entries(byName).map(([name, g]) => {
      const any = g.both || g.left || g.right;
      const bound = el("td", { class: "num" }, `${any.sense === "min" ? "≥" : "≤"} ${num(any.threshold, 3)}`);
      return g.both ? el("tr", {}, label(name), el("td", { colspan: 2, class: "num" + (g.both.passes ? "" : " fail") }, (g.both.passes ? "" : "✗ ") + fmt(g.both.value)), bound)
        : el("tr", {}, label(name), cell(g.left), cell(g.right), bound);
    });
    const others = {};
    for (const [k, v] of Object.entries(d.metrics || {})) {
      const m = k.match(/^(.*)_(left|right)$/);
      const [name, side] = m ? [m[1], m[2]] : [k, "both"];
      if (!(name in byName)) (others[name] = others[name] || {})[side] = v;
    }
    for (const name of Object.keys(others).sort()) {
      const g = others[name];
      rows.push("both" in g ? el("tr", {}, label(name), el("td", { colspan: 2, class: "num" }, fmt(g.both)), el("td", { class: "num" }, "–"))
        : el("tr", {}, label(name), el("td", { class: "num" }, fmt(g.left)), el("td", { class: "num" }, fmt(g.right)), el("td", { class: "num" }, "–")));
    }
    return rows;
  }

  function renderDetails(d) {
    const r = d.residual;
    const mm = (x) => num(1000 * x, 2);
    $("key-table").tBodies[0].replaceChildren(...kvRows([
      ["residual", r ? `${num(r.residual_mm, 2)} mm (spec 10 mm)` : "not triangulated", r && r.over_spec ? "over" : ""],
      ["ray gap", r && r.ray_gap_m !== null ? mm(r.ray_gap_m) + " mm" : "–"],
      ["automatic verdict", d.auto_verdict || "not detected", d.auto_verdict === "rejected" ? "over" : ""],
      ["acceptance margin", d.acceptance_margin === null ? "–" : num(d.acceptance_margin, 3), d.near_boundary ? "over" : ""],
      ["scores (left, right)", `${num(d.score_left, 3)}, ${num(d.score_right, 3)}`],
    ]));
    $("rejected-by").replaceChildren(...(d.rejected_by || []).map((why) => el("li", {}, "rejected: " + why)));
    const residualRows = r ? [
      ["length", num(r.residual_mm, 2) + " mm", r.over_spec ? "over" : ""],
      ["x, y, z (rover)", r.residual_m.map(mm).join(", ") + " mm"],
      ["kinematic (rover)", r.kinematic_m.map((x) => num(x, 4)).join(", ") + " m"],
      ["vision (rover)", r.vision_m.map((x) => num(x, 4)).join(", ") + " m"],
      ["ray gap", r.ray_gap_m === null ? "–" : mm(r.ray_gap_m) + " mm"],
      ["image left", r.image_residual_left_px ? r.image_residual_left_px.map((x) => num(x, 2)).join(", ") + " px" : "–"],
      ["image right", r.image_residual_right_px ? r.image_residual_right_px.map((x) => num(x, 2)).join(", ") + " px" : "–"],
    ] : [["residual", d.reason || "none (not triangulated)"]];
    $("residual-table").tBodies[0].replaceChildren(...kvRows(residualRows));
    $("metrics-table").tBodies[0].replaceChildren(...metricRows(d));
    for (const side of ["left", "right"]) {
      for (const kind of ["coarse", "fine"]) {
        const img = $(`map-${side}-${kind}`);
        img.classList.remove("missing");
        img.onerror = () => { img.src = BLANK; img.classList.add("missing"); };
        const has = side === "left" ? d.has_score_map_left : d.has_score_map_right;
        if (has) img.src = `/api/v1/detections/${d.id}/score-maps/${side}/image` + (kind === "fine" ? "?fine=true" : "");
        else { img.src = BLANK; img.classList.add("missing"); }
      }
    }
    for (const b of document.querySelectorAll("button.verdict")) b.classList.toggle("chosen", b.dataset.verdict === d.my_verdict);
    $("my-verdict").textContent = d.my_verdict ? `your verdict: ${d.my_verdict.replace("_", " ")}` : "not reviewed by you yet";
    const list = $("reviews");
    if (d.reviews === null) {
      list.replaceChildren(el("li", { class: "sub" }, d.my_verdict ? "no reviews" : "others' verdicts are hidden until you give yours (blind review)"));
    } else {
      list.replaceChildren(...d.reviews.map((rv) => el("li", {}, el("b", {}, rv.reviewer), " ", pill(rv.verdict.replace("_", " "), rv.verdict),
        rv.comment ? el("span", { class: "sub" }, " " + rv.comment) : null)));
    }
  }

  function renderHistory(d, events) {
    const names = new Map((d.reviews || []).map((r) => [r.user_id, r.reviewer]));
    const list = $("history");
    if (!events.length) {
      list.replaceChildren(el("li", { class: "sub" }, d.reviews === null && !d.my_verdict ? "hidden until you give your verdict" : "no verdicts yet"));
      return;
    }
    list.replaceChildren(...events.map((e) => el("li", {},
      el("span", { class: "sub" }, `${KV.when(e.created_at)} · `), el("b", {}, names.get(e.user_id) || `user ${e.user_id}`),
      ` v${e.version} `, e.kind === "withdrawn" ? pill("withdrawn", "hidden") : pill(e.verdict.replace("_", " "), e.verdict),
      e.comment && e.kind !== "withdrawn" ? el("span", { class: "sub" }, " " + e.comment) : null)));
  }

  // --- moving and judging ------------------------------------------------------------------
  async function goTo(i) {
    if (i < 0 || i >= state.total) { toast(i < 0 ? "start of the queue" : "end of the queue"); return; }
    const row = await ensureRow(i);
    state.recent = -1;
    if (row) await open(row.id, i);
  }

  // Before the queue's first pose K goes back through your own verdicts, newest first (those
  // of earlier page loads too, kept by the server); J comes forward again, then to the queue.
  function stepThroughVerdicts(delta) {
    const seen = new Set(); // a pose whose verdict changed several times is listed once
    const mine = [...state.undo].reverse().filter((x) => !seen.has(x.id) && seen.add(x.id));
    const to = state.recent - delta;
    if (delta > 0 && state.recent < 0) return false;
    if (to < 0) { state.recent = -1; goTo(0); return true; }
    if (to >= mine.length) { toast(mine.length ? "the oldest of your verdicts that can be undone" : "start of the queue"); return true; }
    state.recent = to;
    open(mine[to].id, -1, { context: `your verdicts (${to + 1} of ${mine.length}, newest first)` });
    return true;
  }

  function step(delta) {
    if ((state.recent >= 0 || (delta < 0 && state.index <= 0)) && stepThroughVerdicts(delta)) return;
    if (state.index < 0) {
      if (delta > 0 && state.total) return goTo(0);
      toast("this pose is not in the queue: J opens the queue's first pose");
      return;
    }
    return goTo(state.index + delta);
  }

  function verdict(value) {
    const pose = state.shown;
    if (!pose || viewer.dataset.state !== "ready") {
      toast(viewer.dataset.state === "loading" ? "wait: the pose's images are still loading" : "no pose to judge");
      return;
    }
    const d = pose.d; const index = state.index;
    const comment = $("comment").value;
    const saved = api(`/detections/${d.id}/reviews`, { method: "POST", body: { verdict: value, comment } });
    saved.detectionId = d.id;
    state.saving.add(saved);
    saved.finally(() => state.saving.delete(saved)).catch(() => {});
    const entry = { id: d.id, index, value, comment, label: `sol ${d.sol} ${d.pose_key}`, saved };
    // every change is on the stack: undo after undo takes back each change of a pose in turn
    state.undo.push(entry);
    state.redo = []; // a new verdict ends what can be redone
    state.recent = -1;
    forget(d.id);
    if (index >= 0 && state.rows[index]) state.rows[index] = { ...state.rows[index], my_verdict: value, judgedHere: true };
    renderQueue();
    saved.then(() => toast(`${value.replace("_", " ")} · ${entry.label}`, { label: "Undo", run: undo }), (error) => {
      state.undo = state.undo.filter((x) => x !== entry);
      if (index >= 0 && state.rows[index]) state.rows[index] = { ...state.rows[index], my_verdict: d.my_verdict };
      renderQueue();
      KV.showError(new Error(`the verdict on ${entry.label} was not saved: ${error.message}`));
    });
    if (index >= 0 && index + 1 < state.total) return goTo(index + 1);
    return saved.then(() => open(d.id, index), () => {}).then(() => {
      if (index >= 0) toast(`${value.replace("_", " ")} · ${entry.label} · end of the queue`, { label: "Undo", run: undo });
    });
  }

  async function undo() {
    const last = state.undo.pop();
    if (!last) { toast("nothing to undo"); return; }
    try {
      const review = await last.saved;
      await api(`/detections/${last.id}/reviews/undo`, { method: "POST", body: { version: review.version } });
    } catch (error) {
      KV.showError(error);
      return;
    }
    state.redo.push(last);
    forget(last.id);
    toast(`undone: ${last.value.replace("_", " ")} on ${last.label}`, { label: "Redo", run: redo });
    await reopen(last);
  }

  // Redo gives an undone verdict (and its comment) again, newest undone first; a new verdict
  // empties the redo stack.
  async function redo() {
    const next = state.redo.pop();
    if (!next) { toast("nothing to redo"); return; }
    const saved = api(`/detections/${next.id}/reviews`, { method: "POST", body: { verdict: next.value, comment: next.comment || "" } });
    const entry = { ...next, saved };
    try {
      await saved;
    } catch (error) {
      KV.showError(error);
      return;
    }
    state.undo.push(entry);
    forget(next.id);
    toast(`redone: ${next.value.replace("_", " ")} on ${next.label}`, { label: "Undo", run: undo });
    await reopen(next);
  }

  // Open the pose of an undone or redone verdict, where it is in this queue.
  async function reopen(entry) {
    state.recent = -1;
    let index = entry.index;
    if (index === null) { // a verdict of an earlier page load: where is it in this queue?
      index = (await api("/detections/position" + query({ ...state.filters, detection_id: entry.id }))).index;
      if (index >= 0) await ensureRow(index);
      entry.index = index;
    }
    await open(entry.id, index);
  }

  // The server keeps every verdict: the undo stack starts with your verdicts of earlier page
  // loads that can still be undone (oldest at the bottom), so Ctrl+Z survives a reload.
  // Every change of a pose's verdict is listed (newest first), so undo walks its whole history.
  async function loadUndoable() {
    const earlier = await api("/reviews/mine/undoable?limit=50");
    const versions = await Promise.all(state.undo.map((x) => x.saved.then((r) => `${x.id}:${r.version}`, () => "")));
    const here = new Set(versions);
    const old = earlier.filter((v) => !here.has(`${v.detection_id}:${v.version}`)).reverse().map((v) => ({
      id: v.detection_id, index: null, value: v.verdict, comment: v.comment, label: `sol ${v.sol} ${v.pose_key}`,
      saved: Promise.resolve({ version: v.version }),
    }));
    state.undo = [...old, ...state.undo];
  }

  for (const b of document.querySelectorAll("button.verdict")) b.onclick = () => verdict(b.dataset.verdict);
  $("next").onclick = () => step(1);
  $("prev").onclick = () => step(-1);

  // --- help ----------------------------------------------------------------------------------
  const help = $("help");
  function setHelp(on) {
    help.hidden = !on;
    if (on) $("help-close").focus();
  }
  $("help-open").onclick = () => setHelp(true);
  $("help-close").onclick = () => setHelp(false);
  help.addEventListener("click", (event) => { if (event.target === help) setHelp(false); });

  document.addEventListener("keydown", (event) => {
    if (!help.hidden) {
      if (event.key === "Escape" || event.key === "?") { event.preventDefault(); setHelp(false); }
      return;
    }
    if (event.target.matches("input, select, textarea")) {
      if (event.key === "Escape") event.target.blur();
      if (event.key === "Enter" && event.target.id === "comment") event.target.blur();
      return;
    }
    const ctrl = event.ctrlKey || event.metaKey;
    if (ctrl && (event.key.toLowerCase() === "y" || (event.shiftKey && event.key.toLowerCase() === "z"))) { event.preventDefault(); redo(); return; }
    if (ctrl && event.key.toLowerCase() === "z") { event.preventDefault(); undo(); return; }
    if (event.ctrlKey || event.metaKey || event.altKey) return;
    const keys = {
      f: () => verdict("found"), n: () => verdict("not_found"), u: () => verdict("unsure"),
      j: () => step(1), ArrowRight: () => step(1), k: () => step(-1), ArrowLeft: () => step(-1),
      o: () => setOverlays(!state.overlays), "+": () => zoomBoth(1.5), "=": () => zoomBoth(1.5),
      "-": () => zoomBoth(1 / 1.5), 0: fitBoth, z: () => focusBoth(), "?": () => setHelp(true),
      c: () => $("comment").focus(),
    };
    const action = keys[event.key];
    if (action) { event.preventDefault(); action(); }
  });

  // --- start, apply, back to the queue -------------------------------------------------------
  function emptyMessage() {
    const f = state.filters;
    return f.queue === "true" || f.mine_unreviewed === "true"
      ? "Untick \"needs review\" and \"not yet reviewed by me\" to browse every detection, or widen the filters."
      : "No detection matches: widen the filters.";
  }

  async function openFirst() {
    const rows = await loadQueue();
    if (rows.length) return open(rows[0].id, 0);
    const any = await api("/detections?limit=1");
    return any.length ? clearViewer("Nothing to review with these filters", emptyMessage())
      : clearViewer("No detections yet", "Run a detect job for a dataset and model set from the dashboard; its detections queue here.");
  }

  async function backToQueue() {
    history.replaceState(null, "", pageUrl());
    await openFirst();
  }

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const filters = readFilters();
    const problem = filterProblem(filters);
    showFilterError(problem);
    if (problem) return;
    state.filters = filters;
    history.replaceState(null, "", pageUrl());
    try {
      await openFirst();
    } catch (error) {
      KV.showError(error);
      clearViewer("The queue could not be loaded", error.message);
    }
  });

  async function start() {
    const params = new URLSearchParams(location.search);
    fillForm(form, params);
    state.filters = readFilters();
    const problem = filterProblem(state.filters);
    showFilterError(problem);
    if (problem) return clearViewer("The filters in the link are not valid", problem[1]);
    const wanted = Number(params.get("detection"));
    const from = params.get("from") || "";
    if (!wanted) return openFirst();
    const [position] = await Promise.all([
      api("/detections/position" + query({ ...state.filters, detection_id: wanted })), loadQueue()]);
    if (position.index >= 0) await ensureRow(position.index);
    return open(wanted, position.index, { context: from });
  }

  loadUndoable().catch((error) => KV.showError(error));
  start().catch((error) => {
    KV.showError(error);
    if (!state.shown) clearViewer("The queue could not be loaded", error.message);
  });
})();
