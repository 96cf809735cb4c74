/* An episode's own page (activetouch view): its scene, nothing else. */
"use strict";
(async function () {
  const data = await AT.load("at-data");
  new AT.Scene(document.getElementById("replay"), data.replay, data.mesh);
  document.body.dataset.ready = "1";
})();
