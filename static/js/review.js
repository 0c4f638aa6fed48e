/* Review queue: the queue (most suspect first), a stereo pair with the predicted and detected
   templates, zoom and pan, score maps, metrics, the residual, verdicts with shortcuts.

   Overlay geometry: an image position (sample u, line v) has integer values at pixel centres,
   so it is drawn at (u + 0.5, v + 0.5) in the SVG's image coordinates; the zoom group maps
   image coordinates p to view coordinates t + z * p (its data-zoom, data-tx, data-ty). */
"use strict";
(() => {
  const { api, el, num, pill, query, formParams, fillForm, toast } = KV;
  const SVG = "http://www.w3.org/2000/svg";
  const BLANK = "data:image/svg+xml," + encodeURIComponent('<svg xmlns="http://www.w3.org/2000/svg" width="1" height="1"/>');
  const form = document.getElementById("queue-filters");
  const views = [...document.querySelectorAll("svg.cam-view")];
  const state = { queue: [], current: null, history: [], view: { left: { z: 1, tx: 0, ty: 0 }, right: { z: 1, tx: 0, ty: 0 } }, size: [1024, 1024], overlays: true };

  fillForm(form, new URLSearchParams(location.search));
  const wanted = new URLSearchParams(location.search).get("detection");

  function params() {
    const p = formParams(form);
    return { ...p, limit: 500 };
  }

  function svg(tag, attrs) {
    const node = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    return node;
  }

  // --- queue -------------------------------------------------------------------------------
  async function loadQueue() {
    state.queue = await api("/detections" + query(params()));
    document.getElementById("queue-count").textContent = state.queue.length;
    renderQueue();
    return state.queue;
  }

  function renderQueue() {
    const list = document.getElementById("queue-list");
    list.replaceChildren(...state.queue.map((d, i) => {
      const r = d.residual ? d.residual.residual_mm : null;
      return el("li", { "data-id": d.id, class: state.current && d.id === state.current.id ? "current" : "", onclick: () => open(d.id) },
        el("span", {}, `sol ${d.sol} · ${d.pose_key}`),
        el("span", { class: r !== null && r > 10 ? "over" : "" }, r === null ? "–" : num(r, 1) + " mm"),
        el("span", { class: "why" }, `${i + 1}. ${d.queue_reason || d.auto_verdict || ""}`));
    }));
    const cur = list.querySelector("li.current");
    if (cur) cur.scrollIntoView({ block: "nearest" });
  }

  // --- view transform (one per camera) ------------------------------------------------------
  const FOCUS_ZOOM = 4;
  const sideOf = (v) => v.dataset.side;

  function applyView() {
    for (const v of views) {
      const { z, tx, ty } = state.view[sideOf(v)];
      const g = v.querySelector("g.zoom");
      g.setAttribute("transform", `translate(${tx} ${ty}) scale(${z})`);
      g.dataset.zoom = z; g.dataset.tx = tx; g.dataset.ty = ty;
      for (const m of v.querySelectorAll(".marker-dot")) m.setAttribute("r", 3 / z);
      for (const m of v.querySelectorAll(".marker-cross")) m.setAttribute("d", cross(+m.dataset.x, +m.dataset.y, 8 / z));
    }
  }

  function clampView(side) {
    const v = state.view[side]; const [w, h] = state.size;
    v.tx = Math.min(0, Math.max(w - w * v.z, v.tx));
    v.ty = Math.min(0, Math.max(h - h * v.z, v.ty));
  }

  function zoomAt(side, factor, sx, sy) {
    const v = state.view[side];
    const z = Math.min(64, Math.max(1, v.z * factor));
    const k = z / v.z;
    v.tx = sx - (sx - v.tx) * k; v.ty = sy - (sy - v.ty) * k; v.z = z;
    clampView(side);
  }

  function fiducialCentre(side) {
    const d = state.current; if (!d) return null;
    return d["detected_" + side] || d["predicted_" + side];
  }

  // Zoom both views by the same factor, each about its fiducial (or the view centre).
  function zoomBoth(factor) {
    for (const side of ["left", "right"]) {
      const c = fiducialCentre(side); const v = state.view[side];
      const [sx, sy] = c ? [v.tx + v.z * (c[0] + 0.5), v.ty + v.z * (c[1] + 0.5)] : [state.size[0] / 2, state.size[1] / 2];
      zoomAt(side, factor, sx, sy);
    }
    applyView();
  }

  function fitBoth() { state.view = { left: { z: 1, tx: 0, ty: 0 }, right: { z: 1, tx: 0, ty: 0 } }; applyView(); }

  function focusBoth(z = FOCUS_ZOOM) {
    const [w, h] = state.size;
    for (const side of ["left", "right"]) {
      const c = fiducialCentre(side);
      state.view[side] = c ? { z, tx: w / 2 - z * (c[0] + 0.5), ty: h / 2 - z * (c[1] + 0.5) } : { z: 1, tx: 0, ty: 0 };
      clampView(side);
    }
    applyView();
  }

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
      const start = toView(v, event); const t0 = { ...state.view[side] };
      v.classList.add("dragging"); v.setPointerCapture(event.pointerId);
      const move = (e) => {
        const p = toView(v, e);
        state.view[side].tx = t0.tx + p[0] - start[0]; state.view[side].ty = t0.ty + p[1] - start[1];
        clampView(side); applyView();
      };
      const up = () => { v.classList.remove("dragging"); v.removeEventListener("pointermove", move); v.removeEventListener("pointerup", up); };
      v.addEventListener("pointermove", move); v.addEventListener("pointerup", up);
    });
    v.addEventListener("dblclick", () => focusBoth());
  }
  document.getElementById("zoom-in").onclick = () => zoomBoth(1.5);
  document.getElementById("zoom-out").onclick = () => zoomBoth(1 / 1.5);
  document.getElementById("zoom-reset").onclick = fitBoth;
  document.getElementById("zoom-focus").onclick = () => focusBoth();
  const toggle = document.getElementById("toggle-overlays");
  toggle.onchange = () => setOverlays(toggle.checked);
  function setOverlays(on) {
    state.overlays = on; toggle.checked = on;
    for (const g of document.querySelectorAll("g.overlay")) g.classList.toggle("off", !on);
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

  function drawCamera(side, d, overlay) {
    const v = document.getElementById("view-" + side);
    const [w, h] = overlay.image_size;
    state.size = [w, h];
    v.setAttribute("viewBox", `0 0 ${w} ${h}`);
    v.dataset.width = w; v.dataset.height = h;
    const image = v.querySelector("image.frame");
    image.setAttribute("width", w); image.setAttribute("height", h);
    const href = (side === "left" ? d.has_left_image : d.has_right_image) === false ? "" : `/api/v1/poses/${d.pose_id}/images/${side}`;
    image.setAttribute("href", href);
    const layer = v.querySelector("g.overlay");
    layer.replaceChildren();
    drawTemplate(layer, "predicted", overlay.predicted);
    drawTemplate(layer, "detected", overlay.detected);
    layer.classList.toggle("off", !state.overlays);
    const shift = overlay.predicted && overlay.detected
      ? `shift ${num(overlay.detected.centre[0] - overlay.predicted.centre[0], 2)}, ${num(overlay.detected.centre[1] - overlay.predicted.centre[1], 2)} px` : "";
    document.getElementById("cap-" + side).textContent = [shift, overlay.note].filter(Boolean).join(" · ");
  }

  function kvRows(pairs) {
    return pairs.map(([k, v, cls]) => el("tr", {}, el("td", {}, k), el("td", { class: "num " + (cls || "") }, v)));
  }

  function renderDetails(d) {
    const r = d.residual;
    const mm = (x) => num(1000 * x, 2);
    const residualRows = r ? [
      ["length", num(r.residual_mm, 2) + " mm", r.over_spec ? "over" : ""],
      ["x, y, z (rover)", r.residual_m.map(mm).join(", ") + " mm"],
      ["kinematic (rover)", r.kinematic_m.map((x) => num(x, 4)).join(", ") + " m"],
      ["vision (rover)", r.vision_m.map((x) => num(x, 4)).join(", ") + " m"],
      ["ray gap", r.ray_gap_m === null ? "–" : mm(r.ray_gap_m) + " mm"],
      ["image left", r.image_residual_left_px ? r.image_residual_left_px.map((x) => num(x, 2)).join(", ") + " px" : "–"],
      ["image right", r.image_residual_right_px ? r.image_residual_right_px.map((x) => num(x, 2)).join(", ") + " px" : "–"],
    ] : [["residual", d.reason || "none (not triangulated)"]];
    document.getElementById("residual-table").tBodies[0].replaceChildren(...kvRows(residualRows));
    const fmt = (v) => (typeof v === "number" ? num(v, 3) : v === undefined || v === null ? "–" : String(v));
    const grouped = {};
    for (const [k, v] of Object.entries(d.metrics || {})) {
      const m = k.match(/^(.*)_(left|right)$/);
      const [name, side] = m ? [m[1], m[2]] : [k, "both"];
      (grouped[name] = grouped[name] || {})[side] = v;
    }
    const rowsM = [
      el("tr", {}, el("td", {}, "automatic verdict"), el("td", { colspan: 2, class: "num" }, d.auto_verdict || "–")),
      el("tr", {}, el("td", {}, "acceptance margin"), el("td", { colspan: 2, class: "num" + (d.near_boundary ? " over" : "") },
        d.acceptance_margin === null ? "–" : num(d.acceptance_margin, 3))),
      el("tr", {}, el("td", {}, "score"), el("td", { class: "num" }, num(d.score_left, 3)), el("td", { class: "num" }, num(d.score_right, 3))),
      ...Object.keys(grouped).sort().map((name) => {
        const g = grouped[name];
        // "normal_offset_px" reads "normal offset (px)": the unit apart, and the name can wrap.
        const label = el("td", { title: name }, name.replace(/_(px|mm|deg|rad|m)$/, " ($1)").replace(/_/g, " "));
        return "both" in g
          ? el("tr", {}, label, el("td", { colspan: 2, class: "num" }, fmt(g.both)))
          : el("tr", {}, label, el("td", { class: "num" }, fmt(g.left)), el("td", { class: "num" }, fmt(g.right)));
      }),
    ];
    if (d.reason) rowsM.push(el("tr", {}, el("td", {}, "reason"), el("td", { colspan: 2 }, d.reason)));
    document.getElementById("metrics-table").tBodies[0].replaceChildren(...rowsM);
    for (const side of ["left", "right"]) {
      for (const kind of ["coarse", "fine"]) {
        const img = document.getElementById(`map-${side}-${kind}`);
        img.classList.remove("missing");
        img.onerror = () => { img.src = BLANK; img.classList.add("missing"); };
        const has = side === "left" ? d.has_score_map_left : d.has_score_map_right;
        if (has) img.src = `/api/v1/detections/${d.id}/score-maps/${side}/image` + (kind === "fine" ? "?fine=true" : "");
        else { img.src = BLANK; img.classList.add("missing"); }
      }
    }
    for (const b of document.querySelectorAll("button.verdict")) b.classList.toggle("chosen", b.dataset.verdict === d.my_verdict);
    document.getElementById("my-verdict").textContent = d.my_verdict ? `your verdict: ${d.my_verdict.replace("_", " ")}` : "not reviewed by you yet";
    const list = document.getElementById("reviews");
    if (d.reviews === null) {
      list.replaceChildren(el("li", { class: "muted" }, d.my_verdict ? "no reviews" : "others' verdicts are hidden until you give yours (blind review)"));
    } else {
      list.replaceChildren(...d.reviews.map((rv) => el("li", {}, el("b", {}, rv.reviewer), " ", pill(rv.verdict.replace("_", " "), rv.verdict),
        rv.comment ? el("span", { class: "muted" }, " " + rv.comment) : null)));
    }
  }

  async function open(id, { push = true } = {}) {
    const [d, overlays] = await Promise.all([api(`/detections/${id}`), api(`/detections/${id}/overlays`)]);
    if (push && state.current && state.current.id !== id) state.history.push(state.current.id);
    state.current = d;
    document.getElementById("viewer").dataset.detection = d.id;
    document.getElementById("pose-title").textContent = `Sol ${d.sol} · pose ${d.pose_key} · ${d.fiducial}`;
    document.getElementById("pose-sub").replaceChildren(
      `detection ${d.id} · ${d.resolution} resolution · data set ${d.data_set || "–"} · `, pill(d.auto_verdict || "not detected", d.auto_verdict),
      d.queue_reason ? el("span", { class: "muted" }, " " + d.queue_reason) : null);
    drawCamera("left", d, overlays.left);
    drawCamera("right", d, overlays.right);
    focusBoth();
    renderDetails(d);
    document.dispatchEvent(new CustomEvent("kvres:detection-opened", { detail: { id: d.id } }));
    document.getElementById("comment").value = "";
    renderQueue();
    const url = new URL(location.href); url.searchParams.set("detection", d.id); history.replaceState(null, "", url);
  }

  function step(delta) {
    const ids = state.queue.map((d) => d.id);
    const i = state.current ? ids.indexOf(state.current.id) : -1;
    if (delta < 0 && i <= 0 && state.history.length) return open(state.history.pop(), { push: false });
    const j = i + delta;
    if (j >= 0 && j < ids.length) return open(ids[j]);
    toast(delta > 0 ? "end of the queue" : "start of the queue");
  }

  async function verdict(value) {
    const d = state.current; if (!d) return;
    const comment = document.getElementById("comment").value;
    await api(`/detections/${d.id}/reviews`, { method: "POST", body: { verdict: value, comment } });
    toast(`${value.replace("_", " ")} · sol ${d.sol} ${d.pose_key}`);
    const before = state.queue.map((x) => x.id);
    const at = before.indexOf(d.id);
    await loadQueue();
    const now = new Set(state.queue.map((x) => x.id));
    // The next detection after this one in the old order that is still queued.
    const following = before.slice(at + 1).find((id) => now.has(id) && id !== d.id);
    if (following !== undefined) return open(following);
    if (state.queue.length && !now.has(d.id)) return open(state.queue[0].id);
    if (state.queue.length && now.has(d.id)) return open(d.id, { push: false });
    toast("queue empty: nothing left to review with these filters");
    return open(d.id, { push: false });
  }

  for (const b of document.querySelectorAll("button.verdict")) b.onclick = () => verdict(b.dataset.verdict);
  document.getElementById("next").onclick = () => step(1);
  document.getElementById("prev").onclick = () => step(-1);

  document.addEventListener("keydown", (event) => {
    if (event.target.matches("input, select, textarea")) {
      if (event.key === "Escape") event.target.blur();
      if (event.key === "Enter" && event.target.id === "comment") event.target.blur();
      return;
    }
    if (event.ctrlKey || event.metaKey || event.altKey) return;
    const keys = {
      f: () => verdict("found"), n: () => verdict("not_found"), u: () => verdict("unsure"),
      j: () => step(1), ArrowRight: () => step(1), k: () => step(-1), ArrowLeft: () => step(-1),
      o: () => setOverlays(!state.overlays), "+": () => zoomBoth(1.5), "=": () => zoomBoth(1.5),
      "-": () => zoomBoth(1 / 1.5), 0: fitBoth, z: () => focusBoth(),
      c: () => document.getElementById("comment").focus(),
    };
    const action = keys[event.key];
    if (action) { event.preventDefault(); action(); }
  });

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const url = new URL(location.href);
    url.search = query(formParams(form));
    history.replaceState(null, "", url);
    const q = await loadQueue();
    if (q.length) open(q[0].id, { push: false });
  });

  loadQueue().then(async (q) => {
    if (wanted) return open(Number(wanted), { push: false });
    if (q.length) return open(q[0].id, { push: false });
    const any = await api("/detections?limit=1");
    document.getElementById("pose-title").textContent = any.length ? "Nothing to review with these filters" : "No detections yet";
    document.getElementById("pose-sub").textContent = !any.length
      ? "Run a detect job for a dataset and model set from the dashboard; its detections queue here."
      : form.queue.checked || form.mine_unreviewed.checked
        ? "Untick \"needs review\" and \"not yet reviewed by me\" to browse every detection, or widen the filters."
        : "No detection matches: widen the filters.";
  }).catch(KV.showError);
})();
