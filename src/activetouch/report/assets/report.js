/* report.html: the figures, the runs and their replays, from the page's embedded data. */
"use strict";
(async function () {
  const data = await AT.load("at-data");
  const el = AT.el;
  const PALETTE = ["#1f77b4", "#e8720c", "#2ca02c", "#d62728", "#7b3fb5", "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"];
  const colour = {};
  data.figures.curves.forEach((c, i) => (colour[c.policy] ??= PALETTE[Object.keys(colour).length % PALETTE.length]));
  const f2 = (v) => (v === null || v === undefined ? "–" : Number(v).toFixed(2));

  // --- figures ------------------------------------------------------------------------------
  const figs = document.getElementById("figures-body");
  figs.replaceChildren(); // the "drawing" placeholder, there until the script runs
  const estimators = [...new Set(data.figures.curves.map((c) => c.estimator))];
  const box = (title, note) => {
    const div = el("figure", { class: "at-figure" });
    figs.append(div);
    const body = el("div");
    div.append(body, el("figcaption", {}, el("b", {}, title), note ? " " + note : ""));
    return body;
  };
  for (const est of estimators) {
    const curves = data.figures.curves.filter((c) => c.estimator === est);
    // Bands only for random and the policy with the lowest median at the last touch: six bands are mud.
    const last = (c) => c.rotation[c.rotation.length - 1][1] ?? Infinity;
    const best = curves.filter((c) => c.policy !== "random").sort((a, b) => last(a) - last(b))[0];
    const banded = (c) => c.policy === "random" || c === best;
    const series = (pick, unit, withFloor) => {
      const out = [];
      for (const c of curves) {
        out.push({
          name: c.policy, colour: colour[c.policy], band: banded(c),
          points: c.touches.map((t, i) => {
            const [lo, med, hi] = pick(c)[i];
            return { x: t, y: med, lo, hi, tip: `${t} touches: median ${f2(med)} ${unit} (quartiles ${f2(lo)}–${f2(hi)}), ${c.runs[i]} runs` };
          }),
        });
        if (withFloor)
          out.push({
            name: `${c.policy} floor`, group: c.policy, legend: false, colour: colour[c.policy], dash: "4 3", width: 1.2, opacity: 0.7, pointRadius: 2,
            points: c.touches.map((t, i) => ({ x: t, y: c.floor[i], tip: `${t} touches: median floor ${f2(c.floor[i])}°` })),
          });
      }
      return out;
    };
    AT.chart(box(`Rotation error, ${est}`, "median over runs (log scale), quartile bands for random and the best policy; dashed: each policy's Cramér-Rao floor of the touches it took. Click a legend entry to hide or show it."), {
      width: 460, height: 300, x: { label: "touches" }, y: { label: "rotation error (deg)", log: true }, series: series((c) => c.rotation, "°", true),
    });
    AT.chart(box(`Position error, ${est}`, "median over runs (log scale), quartile bands for random and the best policy."), {
      width: 460, height: 300, x: { label: "touches" }, y: { label: "position error (mm)", log: true }, series: series((c) => c.position_mm, "mm", false),
    });
    AT.chart(box(`Success, ${est}`, "rotation < 5° and position < 5 mm; bands: 95 % Wilson intervals (random and the best policy); hover for the counts."), {
      width: 460, height: 300, x: { label: "touches" }, y: { label: "success rate", min: 0, max: 1 },
      series: curves.map((c) => ({
        name: c.policy, colour: colour[c.policy], band: banded(c),
        points: c.touches.map((t, i) => {
          const [rate, lo, hi, wins, total] = c.success[i];
          return { x: t, y: rate, lo, hi, tip: `${t} touches: ${wins} of ${total} (${Math.round(100 * lo)}–${Math.round(100 * hi)} %)` };
        }),
      })),
    });
  }
  const cal = data.figures.calibration;
  if (cal.length) {
    const touches = [...new Set(cal.map((c) => c.touch))].sort((a, b) => a - b);
    const select = el("select", { id: "calibration-touch", "aria-label": "touch count" }, ...touches.map((t) => el("option", { value: t }, `${t} touches`)));
    select.value = String(touches[touches.length - 1]);
    const holder = el("div", { class: "at-cal-grid" });
    document.getElementById("calibration-body").append(el("label", {}, "Calibration at ", select), holder);
    const draw = () => {
      holder.replaceChildren();
      for (const c of cal.filter((c) => String(c.touch) === select.value)) {
        const div = el("figure", { class: "at-figure" });
        holder.append(div);
        const body = el("div");
        div.append(body, el("figcaption", {}, el("b", {}, `${c.policy}, ${c.touch} touches`), ` ${c.estimates} estimates. Bars: share right per confidence bin, with its 95 % interval; n: estimates in the bin (pale: few); diagonal: perfect calibration.`));
        AT.chart(body, {
          width: 400, height: 280, x: { label: "stated confidence", min: 0, max: 1 }, y: { label: "share right", min: 0, max: 1.08 }, diagonal: true,
          bars: c.bins.map(([low, high, n, mean, rate, lo, hi]) => ({
            x0: low, x1: high, y: rate, lo, hi, label: `n=${n}`, opacity: 0.25 + 0.65 * Math.min(1, n / 20),
            tip: `confidence ${low.toFixed(1)}–${high.toFixed(1)}: ${n} estimates, mean confidence ${mean.toFixed(2)}, right ${Math.round(100 * rate)} % (95 %: ${Math.round(100 * lo)}–${Math.round(100 * hi)} %)`,
          })),
          vlines: [{ x: 0.9, label: "confident ≥ 0.9" }],
        });
      }
    };
    select.addEventListener("change", draw);
    draw();
  }

  // --- every run: its confidence against its error, a click replays it ------------------------
  const withConfidence = data.runs.filter((r) => r.confidence !== null && r.confidence !== undefined && !r.failure);
  function scatter() {
    if (!withConfidence.length) return;
    const policies = [...new Set(withConfidence.map((r) => r.policy))];
    AT.chart(box("Every run: confidence against rotation error", "at the last touch (log scale), one point per run; upper right is confident and wrong. Click a point to replay its run."), {
      width: 460, height: 300, x: { label: "confidence", min: 0, max: 1 }, y: { label: "rotation error (deg)", log: true },
      series: policies.map((p) => ({
        name: p, colour: colour[p], line: false, band: false, pointRadius: 4,
        points: withConfidence.filter((r) => r.policy === p).map((r) => ({
          x: r.confidence, y: Math.max(r.rotation_deg, 0.01), id: keyOf(r), onclick: () => open(r),
          tip: `${r.object} run ${r.run} (${r.estimator}): ${f2(r.rotation_deg)}°, confidence ${r.confidence}`,
        })),
      })),
      vlines: [{ x: 0.9, label: "0.9" }],
      hlines: [{ y: 10, label: "10°" }],
    });
  }

  // --- runs and their replays ---------------------------------------------------------------
  // The folder this page is in: the sweep's, which `activetouch view` reads.
  const folder = location.protocol === "file:" ? decodeURIComponent(location.pathname.replace(/\/[^/]*$/, "")) : "DIR";
  const keyOf = (r) => `${r.object}/${r.estimator}/${r.policy}/${r.run}`;
  const panel = document.getElementById("replay");
  let scene = null;
  function open(run, atStop = true) {
    const key = keyOf(run);
    const replay = data.replays[key];
    panel.hidden = false;
    const title = `${run.object} · ${run.estimator} · ${run.policy} · run ${run.run}`;
    if (!replay) {
      scene = null;
      const command = `activetouch view ${folder} --object ${run.object} --estimator ${run.estimator} --policy ${run.policy} --run ${run.run}`;
      const why = run.failure
        ? [el("p", {}, `This episode failed: ${run.failure}`)]
        : data.stored === 0
          ? [el("p", {}, "This sweep stored no replays (it ran before activetouch 0.6.0, or with --no-replay): run it again to replay its runs.")]
          : [el("p", {}, `This run's replay is not embedded in the page (the page holds at most ${data.limit}). Open it on its own:`), el("pre", {}, command)];
      panel.replaceChildren(el("h3", {}, title), ...why);
    } else {
      scene = new AT.Scene(panel, replay, data.meshes[run.object], { title });
      // Open where the robot would have stopped: the frame of that touch.
      const at = atStop && run.stop_touch ? replay.frames.findIndex((f) => f.contacts === run.stop_touch) : -1;
      if (at >= 0) scene.show(at);
    }
    panel.dataset.run = key;
    history.replaceState(null, "", "#run=" + encodeURIComponent(key));
    panel.scrollIntoView({ block: "nearest" });
  }
  const columns = [
    ["object", (r) => r.object], ["estimator", (r) => r.estimator], ["policy", (r) => r.policy], ["run", (r) => r.run],
    ["touches", (r) => r.touches ?? "–"], ["rotation (°)", (r) => f2(r.rotation_deg)], ["floor (°)", (r) => f2(r.floor_deg)],
    ["position (mm)", (r) => f2(r.position_mm)], ["ADI (mm)", (r) => f2(r.adi_mm)], ["confidence", (r) => (r.confidence ?? "–")],
    ["modes", (r) => r.modes ?? "–"], ["missed rays", (r) => r.misses ?? "–"], ["success", (r) => (r.failure ? "failed" : r.success ? "yes" : "no")],
    ["confident and wrong", (r) => (r.confident_wrong ? `${r.confident_wrong} touches` : "")],
    [`stop (≥ ${data.stop_at})`, (r) => (r.stop_touch ? `touch ${r.stop_touch}: ${f2(r.stop_rotation_deg)}°` : "–")],
  ];
  const table = el("table", { class: "at-runs", id: "runs-table" });
  table.append(el("thead", {}, el("tr", {}, ...columns.map(([name]) => el("th", {}, name)))));
  const body = el("tbody");
  for (const run of data.runs) {
    const tr = el("tr", { tabindex: "0", "data-run": keyOf(run), title: "replay this run" }, ...columns.map(([, get]) => el("td", {}, String(get(run)))));
    if (run.confident_wrong) tr.classList.add("at-bad");
    if (run.stop_success === false) {
      tr.classList.add("at-wrong-stop");
      tr.lastChild.title = `a wrong stop: ${f2(run.stop_rotation_deg)}° and ${f2(run.stop_position_mm)} mm off`;
    }
    if (run.failure) tr.classList.add("at-failed");
    if (!data.replays[keyOf(run)]) tr.classList.add("at-no-replay");
    tr.addEventListener("click", () => open(run));
    tr.addEventListener("keydown", (e) => (e.key === "Enter" ? open(run) : null));
    body.append(tr);
  }
  table.append(body);
  const filter = el("input", { type: "search", placeholder: "filter runs (e.g. bunny mi)", "aria-label": "filter runs" });
  filter.addEventListener("input", () => {
    const words = filter.value.toLowerCase().split(/\s+/).filter(Boolean);
    for (const tr of body.rows) tr.hidden = !words.every((w) => tr.textContent.toLowerCase().includes(w));
  });
  document.getElementById("runs-body").replaceChildren(filter, el("div", { class: "at-scroll" }, table));
  scatter();
  for (const t of document.querySelectorAll("table")) AT.sortable(t);
  const hash = decodeURIComponent(location.hash.replace(/^#run=/, ""));
  const linked = data.runs.find((r) => keyOf(r) === hash);
  if (linked) open(linked);
  document.body.dataset.ready = "1";
})();
