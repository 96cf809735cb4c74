/* The live view of a service session: the scene, fetched again whenever the evidence changes. */
"use strict";
(async function () {
  const data = await AT.load("at-data");
  const root = document.getElementById("replay");
  const status = document.getElementById("status");
  // The token the page was opened with (?token=...) goes with every request it makes.
  const token = new URLSearchParams(location.search).get("token");
  const headers = token ? { Authorization: `Bearer ${token}` } : {};
  let scene = new AT.Scene(root, data.scene, data.mesh, { title: data.title });
  let revision = data.scene.revision;
  async function poll() {
    try {
      const response = await fetch(data.scene_url, { headers, cache: "no-store" });
      if (!response.ok) {
        status.textContent = `the session is gone or refused (${response.status}); showing its last state`;
        return;
      }
      const next = await response.json();
      if (next.revision !== revision) {
        revision = next.revision;
        const mesh = next.mesh || null;
        delete next.mesh;
        scene.set(next, mesh);
      }
      status.textContent = `live: ${next.frames[0].contacts} contacts, ${next.frames[0].misses} missed rays · updated ${new Date().toLocaleTimeString()}`;
    } catch (e) {
      status.textContent = "the server does not answer; retrying";
    }
    document.body.dataset.revision = String(revision);
  }
  document.body.dataset.ready = "1";
  document.body.dataset.revision = String(revision);
  setInterval(poll, data.interval_ms);
})();
