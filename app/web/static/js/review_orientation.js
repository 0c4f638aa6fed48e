/* The plate's measured orientation on the review page: the measured normal as a short arrow on
   both images (the kinematic one dashed), and its residual in the Orientation card. Drawn into
   each camera's overlay layer when review.js announces a detection ("kvres:detection-opened"). */
"use strict";
(() => {
  const { api, el, num } = KV;
  const SVG = "http://www.w3.org/2000/svg";
  const shape = (tag, attrs) => {
    const node = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    return node;
  };

  function arrow(kind, a) {
    const [x0, y0] = [a.start[0] + 0.5, a.start[1] + 0.5];
    const [x1, y1] = [a.end[0] + 0.5, a.end[1] + 0.5];
    const g = shape("g", { class: `normal normal-${kind}`, "data-kind": kind });
    g.append(shape("line", { x1: x0, y1: y0, x2: x1, y2: y1 }));
    const len = Math.hypot(x1 - x0, y1 - y0) || 1;
    const [ux, uy] = [(x1 - x0) / len, (y1 - y0) / len];
    const head = Math.min(6, 0.4 * len);
    const left = [x1 - head * ux + 0.5 * head * uy, y1 - head * uy - 0.5 * head * ux];
    const right = [x1 - head * ux - 0.5 * head * uy, y1 - head * uy + 0.5 * head * ux];
    g.append(shape("polygon", { points: `${x1},${y1} ${left.join(",")} ${right.join(",")}` }));
    return g;
  }

  function drawArrows(o) {
    for (const side of ["left", "right"]) {
      const layer = document.querySelector(`#view-${side} g.overlay`);
      if (!layer) continue;
      for (const old of layer.querySelectorAll("g.orientation")) old.remove();
      const g = shape("g", { class: "orientation" });
      const arrows = o.arrows[side] || {};
      if (arrows.kinematic) g.append(arrow("kinematic", arrows.kinematic));
      if (arrows.measured) g.append(arrow("measured", arrows.measured));
      layer.append(g);
    }
  }

  function fillCard(o) {
    const deg = (x) => (x === null || x === undefined ? "–" : num(x, 2) + "°");
    const rows = o.measured ? [
      ["orientation residual", deg(o.angle_deg) + (o.stderr_deg === null ? "" : ` ± ${num(o.stderr_deg, 2)}°`), o.over_spec ? "over" : ""],
      ["azimuth, elevation", `${deg(o.azimuth_deg)}, ${deg(o.elevation_deg)}`],
      ["view angle left, right", `${deg(o.view_angle_left_deg)}, ${deg(o.view_angle_right_deg)}`],
      ["measured normal (rover)", o.normal.map((x) => num(x, 3)).join(", ")],
      ["spec", deg(o.spec_deg)],
      ["observable", o.observable ? "yes" : `no: ${o.observability}`, o.observable ? "" : "muted"],
    ] : [["orientation", o.reason || "not measured"]];
    const body = document.querySelector("#orientation-table tbody");
    if (!body) return;
    body.replaceChildren(...rows.map(([k, v, cls]) => el("tr", {}, el("td", {}, k), el("td", { class: "num " + (cls || "") }, v))));
  }

  document.addEventListener("kvres:detection-opened", async (event) => {
    const o = await api(`/detections/${event.detail.id}/orientation`);
    const viewer = document.getElementById("viewer");
    // moved on: another pose is shown, or is loading (its layers were cleared for it)
    if (!viewer || viewer.dataset.state !== "ready" || String(viewer.dataset.detection) !== String(event.detail.id)) return;
    drawArrows(o);
    fillCard(o);
  });
})();
