/* KVRes pages: the API helper (JSON, CSRF header), small formatting and DOM helpers. */
"use strict";

const KV = (() => {
  const csrf = () => document.querySelector('meta[name="csrf-token"]').content;

  async function api(path, options = {}) {
    const init = { method: options.method || "GET", headers: { Accept: "application/json" }, credentials: "same-origin" };
    if (init.method !== "GET") init.headers["X-CSRF-Token"] = csrf();
    if (options.body !== undefined) {
      init.headers["Content-Type"] = "application/json";
      init.body = JSON.stringify(options.body);
    }
    if (!options.keepError) hideError();
    const response = await fetch("/api/v1" + path, init);
    if (response.status === 401 && !location.pathname.startsWith("/login")) {
      location.href = "/login?next=" + encodeURIComponent(location.pathname + location.search);
      throw new Error("not logged in");
    }
    if (options.onResponse) options.onResponse(response);
    const data = response.headers.get("content-type")?.includes("json") ? await response.json() : null;
    if (!response.ok) throw new Error(`${describe(data && data.detail) || response.statusText} (HTTP ${response.status})`);
    return data;
  }

  // A FastAPI error detail as a sentence: a string as it is, validation errors as "field: message".
  function describe(detail) {
    if (!detail) return "";
    if (typeof detail === "string") return detail;
    if (Array.isArray(detail)) return detail.map((d) => (d.loc ? d.loc.filter((x) => x !== "body").join(".") + ": " : "") + (d.msg || JSON.stringify(d))).join("; ");
    return JSON.stringify(detail);
  }

  // The page's error banner (base.html): a failed API call says what failed instead of leaving
  // a table silently empty.
  function showError(error) {
    const box = document.getElementById("page-error");
    if (!box) return;
    const text = error instanceof Error ? error.message : String(error);
    if (text === "not logged in") return;
    document.getElementById("page-error-text").textContent = text;
    box.hidden = false;
  }

  // A new request clears the banner of an earlier one (it no longer describes the page).
  function hideError() {
    const box = document.getElementById("page-error");
    if (box) box.hidden = true;
  }

  // A link to one pose on the review page with its context: the dataset and model set it was
  // shown under, every detection (not just the queue), and the page it came from.
  function reviewLink(detectionId, { dataset_id = "", model_set_id = "", from = "" } = {}) {
    return "/review" + query({ detection: detectionId, dataset_id, model_set_id, queue: "false", mine_unreviewed: "false", from });
  }

  function query(params) {
    const q = new URLSearchParams();
    for (const [k, v] of Object.entries(params)) {
      if (v === null || v === undefined || v === "") continue;
      if (Array.isArray(v)) v.forEach((x) => q.append(k, x)); else q.append(k, v);
    }
    const s = q.toString();
    return s ? "?" + s : "";
  }

  function formParams(form) {
    const out = {};
    for (const el of form.elements) {
      if (!el.name) continue;
      if (el.type === "checkbox") out[el.name] = el.checked ? "true" : "";
      else if (el.multiple) out[el.name] = [...el.selectedOptions].map((o) => o.value);
      else out[el.name] = el.value.trim();
    }
    return out;
  }

  function fillForm(form, params) {
    for (const el of form.elements) {
      if (!el.name || !params.has(el.name)) continue;
      if (el.type === "checkbox") el.checked = params.get(el.name) === "true";
      else if (el.multiple) { const vals = params.getAll(el.name); [...el.options].forEach((o) => (o.selected = vals.includes(o.value))); }
      else el.value = params.get(el.name);
    }
  }

  function el(tag, attrs = {}, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs)) {
      if (v === null || v === undefined || v === false) continue;
      if (k === "class") node.className = v; else if (k === "text") node.textContent = v;
      // Through the CSSOM: the Content-Security-Policy refuses style attributes.
      else if (k === "style") node.style.cssText = v;
      else if (k.startsWith("on")) node.addEventListener(k.slice(2), v); else node.setAttribute(k, v);
    }
    for (const c of children) if (c !== null && c !== undefined) node.append(c instanceof Node ? c : document.createTextNode(String(c)));
    return node;
  }

  const num = (v, digits = 2) => (v === null || v === undefined || Number.isNaN(v) ? "–" : Number(v).toFixed(digits));
  const pct = (v, digits = 1) => (v === null || v === undefined ? "–" : (100 * v).toFixed(digits) + " %");
  const when = (iso) => (iso ? new Date(iso).toLocaleString() : "–");
  const pill = (text, kind) => el("span", { class: "pill " + (kind || text || "") }, text || "–");

  function fillTable(table, rows) {
    const body = table.tBodies[0];
    body.replaceChildren(...rows);
  }

  // A short message; with an action ({label, run}) it carries a button and stays longer.
  function toast(text, action = null) {
    const t = document.getElementById("toast");
    if (!t) return;
    t.replaceChildren(el("span", {}, text));
    if (action) t.append(el("button", { type: "button", class: "toast-action", onclick: () => { t.hidden = true; action.run(); } }, action.label));
    t.hidden = false;
    clearTimeout(toast.timer); toast.timer = setTimeout(() => (t.hidden = true), action ? 6000 : 2500);
  }

  document.addEventListener("DOMContentLoaded", () => {
    const out = document.getElementById("logout");
    if (out) out.addEventListener("click", async () => { await api("/logout", { method: "POST" }); location.href = "/login"; });
    const close = document.getElementById("page-error-close");
    if (close) close.addEventListener("click", () => (document.getElementById("page-error").hidden = true));
  });
  window.addEventListener("unhandledrejection", (event) => showError(event.reason));

  return { api, query, formParams, fillForm, el, num, pct, when, pill, fillTable, toast, showError, hideError, reviewLink };
})();
