"use strict";
document.getElementById("login-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const form = event.target;
  const error = document.getElementById("login-error");
  error.hidden = true;
  try {
    await KV.api("/login", { method: "POST", body: { username: form.username.value, password: form.password.value } });
    location.href = form.dataset.next || "/";
  } catch (e) {
    // A throttled or busy server says when to try again; anything else is the credentials.
    error.textContent = /HTTP (429|503)/.test(e.message) ? e.message : "Wrong username or password.";
    error.hidden = false;
  }
});
