/* The live view of a service session: the scene, fetched again whenever the evidence changes. */
"use strict";
(async function () {
  const data = await AT.load("at-data");
  const root = document.getElementById("replay");
  const status = document.getElementById("status");
  // The token the page was opened with (?token=...) goes with every request it makes.
  const token = new URLSearchParams(location.search).get("token");
  const headers = token ? { Authorization: `Bearer ${token}` } : {};
  // The frames seen since the page opened: the slider goes back over the session's touches.
  let shown = data.scene;
  const scene = new AT.Scene(root, shown, data.mesh);
  let revision = shown.revision;
  let object = shown.object;
  /** The next state as one more frame, or in place of the last one (the same evidence, a proposal
   * added); a retraction rewrites the evidence, and the history starts again. */
  function grow(next) {
    const frame = next.frames[0];
    const last = shown.frames[shown.frames.length - 1];
    const same = (a, b) => JSON.stringify(a) === JSON.stringify(b);
    const kept = same(shown.contacts, next.contacts.slice(0, shown.contacts.length)) && same(shown.misses, next.misses.slice(0, shown.misses.length)) && next.object === shown.object;
    let frames = kept ? shown.frames.slice() : [];
    if (kept && last.contacts === frame.contacts && last.misses === frame.misses) frames.pop();
    frames.push(frame);
    return { ...next, frames };
  }
  async function poll() {
    try {
      const response = await fetch(`${data.scene_url}?shown=${encodeURIComponent(object)}`, { headers, cache: "no-store" });
      if (!response.ok) {
        status.textContent = `the session is gone or refused (${response.status}); showing its last state`;
        return;
      }
      const next = await response.json();
      if (next.revision !== revision) {
        revision = next.revision;
        const mesh = next.mesh || null;
        delete next.mesh;
        object = next.object;
        shown = grow(next);
        scene.set(shown, mesh);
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
