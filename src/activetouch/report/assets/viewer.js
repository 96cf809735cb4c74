/* activetouch pages: the embedded data, a 3-D scene of touches, SVG charts, sortable tables.
   Written for activetouch; no libraries, no network: every page inlines this file once. */
"use strict";
(function () {
  const AT = (window.AT = {});

  // --- data ---------------------------------------------------------------------------------

  /** The page's data: JSON in a <script> element, or gzip + base64 (data-encoding). */
  AT.load = async function (id) {
    const el = document.getElementById(id);
    if (el.dataset.encoding !== "gzip+base64") return JSON.parse(el.textContent);
    const bytes = Uint8Array.from(atob(el.textContent.trim()), (c) => c.charCodeAt(0));
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return JSON.parse(await new Response(stream).text());
  };

  const el = (tag, attrs, ...children) => {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "class") node.className = v;
      else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
      else node.setAttribute(k, v);
    }
    for (const c of children) node.append(c);
    return node;
  };
  AT.el = el;
  const fmt = (v, digits = 2) => (v === undefined || v === null ? "–" : Number(v).toFixed(digits));

  // --- a tooltip shared by the charts -------------------------------------------------------

  let tip = null;
  function showTip(event, text) {
    if (!tip) tip = document.body.appendChild(el("div", { class: "at-tip", role: "tooltip" }));
    tip.textContent = text;
    tip.style.display = "block";
    tip.style.left = event.pageX + 12 + "px";
    tip.style.top = event.pageY + 12 + "px";
  }
  function hideTip() {
    if (tip) tip.style.display = "none";
  }

  // --- rotations ----------------------------------------------------------------------------

  /** Row-major 3×3 of a quaternion w, x, y, z (normalised here: they are stored rounded). */
  function matrix(q) {
    const n = Math.hypot(q[0], q[1], q[2], q[3]);
    const [w, x, y, z] = q.map((c) => c / n);
    return [
      1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
      2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
      2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ];
  }
  /** A stored pose (7 integers) as {R, t} in metres. */
  function pose(code, unit) {
    return { R: matrix(code.slice(0, 4)), t: code.slice(4, 7).map((c) => c * unit) };
  }
  function moved(p, vertices) {
    const { R, t } = p;
    const out = new Float64Array(vertices.length);
    for (let i = 0; i < vertices.length; i += 3) {
      const x = vertices[i], y = vertices[i + 1], z = vertices[i + 2];
      out[i] = R[0] * x + R[1] * y + R[2] * z + t[0];
      out[i + 1] = R[3] * x + R[4] * y + R[5] * z + t[1];
      out[i + 2] = R[6] * x + R[7] * y + R[8] * z + t[2];
    }
    return out;
  }

  /** Viridis, five stops, linear in between: t in [0, 1]. */
  function viridis(t) {
    const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
    const s = Math.min(Math.max(t, 0), 1) * (stops.length - 1);
    const i = Math.min(Math.floor(s), stops.length - 2), f = s - i;
    const c = stops[i].map((a, k) => Math.round(a + f * (stops[i + 1][k] - a)));
    return `rgb(${c[0]},${c[1]},${c[2]})`;
  }
  AT.viridis = viridis;
  const MODE_COLOURS = ["#e8720c", "#7b3fb5", "#1f77b4", "#2ca02c", "#d62728", "#8c564b", "#e377c2", "#17becf"];

  // --- the scene ----------------------------------------------------------------------------

  /**
   * One episode or session, drawn on a canvas with a slider over its frames.
   * `episode`: {unit, truth|null, contacts, misses, false, frames}; `mesh`: {vertices, faces}
   * in the object frame, integers of `unit`.
   */
  class Scene {
    constructor(root, episode, mesh, options = {}) {
      this.root = root;
      this.options = options;
      root.classList.add("at-scene");
      root.replaceChildren();
      this.canvas = el("canvas", { width: 640, height: 480, class: "at-canvas", "aria-label": "3-D scene" });
      this.slider = el("input", { type: "range", min: 0, max: 0, value: 0, class: "at-slider", "aria-label": "touch" });
      this.label = el("span", { class: "at-frame-label" });
      this.info = el("div", { class: "at-info" });
      this.track = el("div", { class: "at-track" });
      const back = el("button", { type: "button", onclick: () => this.step(-1), "aria-label": "previous touch" }, "◀");
      const next = el("button", { type: "button", onclick: () => this.step(1), "aria-label": "next touch" }, "▶");
      this.play = el("button", { type: "button", onclick: () => this.toggle() }, "play");
      const controls = el("div", { class: "at-controls" }, back, this.slider, next, this.play, this.label);
      const legend = el(
        "div",
        { class: "at-legend" },
        ...(episode.truth
          ? [el("span", { class: "sw truth" }), "truth ", el("span", { class: "sw est" }), "estimate and its modes (ghosts, by weight) "]
          : [el("span", { class: "sw est" }), "estimate (its other modes: ghosts) "]),
        el("span", { class: "sw contact" }), "contacts ",
        el("span", { class: "sw miss" }), "misses ",
        el("span", { class: "sw chosen" }), "chosen ray ",
        el("span", { class: "sw cands" }), "candidates by score (low → high) · drag to turn, wheel to zoom"
      );
      const left = el("div", { class: "at-left" }, this.canvas, controls, legend);
      root.append(el("div", { class: "at-body" }, left, el("div", { class: "at-right" }, this.info, this.track)));
      this.slider.addEventListener("input", () => this.show(Number(this.slider.value)));
      this.yaw = 0.6;
      this.pitch = 0.35;
      this.zoom = 1;
      this._mouse();
      this.set(episode, mesh);
    }

    /** New data (a live session's next state): keeps the view, shows the last frame. */
    set(episode, mesh) {
      this.episode = episode;
      this.unit = episode.unit;
      if (mesh) {
        this.vertices = Float64Array.from(mesh.vertices, (c) => c * episode.unit);
        this.faces = Int32Array.from(mesh.faces);
      }
      const frames = episode.frames;
      this.slider.max = String(frames.length - 1);
      this.slider.disabled = frames.length < 2;
      this.play.disabled = frames.length < 2;
      this._centre();
      this.show(frames.length - 1);
      this._trackChart();
    }

    step(d) {
      const k = Math.min(Math.max(this.index + d, 0), this.episode.frames.length - 1);
      this.show(k);
    }

    toggle() {
      if (this.timer) {
        clearInterval(this.timer);
        this.timer = null;
        this.play.textContent = "play";
        return;
      }
      if (this.index >= this.episode.frames.length - 1) this.show(0);
      this.play.textContent = "pause";
      this.timer = setInterval(() => {
        if (this.index >= this.episode.frames.length - 1) this.toggle();
        else this.step(1);
      }, 600);
    }

    _centre() {
      // The scene's centre and size: the object where it is (truth, else the estimate).
      const ep = this.episode;
      const code = ep.truth || (ep.frames.length && ep.frames[ep.frames.length - 1].pose);
      const pts = code ? moved(pose(code, this.unit), this.vertices) : this.vertices;
      let lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
      for (let i = 0; i < pts.length; i += 3)
        for (let k = 0; k < 3; k++) {
          lo[k] = Math.min(lo[k], pts[i + k]);
          hi[k] = Math.max(hi[k], pts[i + k]);
        }
      this.centre = lo.map((l, k) => (l + hi[k]) / 2);
      this.radius = Math.max(...lo.map((l, k) => hi[k] - l)) * 0.75 || 0.1;
    }

    _mouse() {
      let last = null;
      this.canvas.addEventListener("pointerdown", (e) => {
        last = [e.clientX, e.clientY];
        this.canvas.setPointerCapture(e.pointerId);
      });
      this.canvas.addEventListener("pointermove", (e) => {
        if (!last) return;
        this.yaw += (e.clientX - last[0]) * 0.01;
        this.pitch = Math.max(-1.5, Math.min(1.5, this.pitch + (e.clientY - last[1]) * 0.01));
        last = [e.clientX, e.clientY];
        this.draw();
      });
      this.canvas.addEventListener("pointerup", () => (last = null));
      this.canvas.addEventListener(
        "wheel",
        (e) => {
          e.preventDefault();
          this.zoom = Math.max(0.3, Math.min(8, this.zoom * Math.exp(-e.deltaY * 0.001)));
          this.draw();
        },
        { passive: false }
      );
    }

    /** Show frame k: the scene, the numbers beside it, the marker on the track. */
    show(k) {
      this.index = Math.max(0, k);
      this.slider.value = String(this.index);
      this.draw();
      this._describe();
      this._markTrack();
    }

    get frame() {
      return this.episode.frames[this.index] || { contacts: 0, misses: 0 };
    }

    _project() {
      // World z up; the camera turns by yaw about z, then tilts by pitch.
      const cy = Math.cos(this.yaw), sy = Math.sin(this.yaw), cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
      const [cx0, cy0, cz0] = this.centre;
      const w = this.canvas.width, h = this.canvas.height;
      const s = (Math.min(w, h) / (2 * this.radius)) * 0.9 * this.zoom;
      return (x, y, z) => {
        const dx = x - cx0, dy = y - cy0, dz = z - cz0;
        const a = cy * dx - sy * dy; // right
        const b = sy * dx + cy * dy; // into the screen, before the tilt
        const depth = cp * b + sp * dz;
        const up = -sp * b + cp * dz;
        return [w / 2 + s * a, h / 2 - s * up, depth];
      };
    }

    draw() {
      const ctx = this.canvas.getContext("2d");
      const w = this.canvas.width, h = this.canvas.height;
      ctx.fillStyle = "#ffffff";
      ctx.fillRect(0, 0, w, h);
      const P = this._project();
      const ep = this.episode, f = this.frame, unit = this.unit;
      const items = []; // [depth, draw function]: the base mesh, rays and points, in one depth order
      const ghosts = []; // the modes' meshes, painted over: sorted with the base they would interleave
      const overlay = []; // contacts and the chosen ray, on top: the evidence is never hidden
      const light = [0.35, -0.5, 0.8];
      const addMesh = (code, fill, alpha, shade, into) => {
        const v = moved(pose(code, unit), this.vertices);
        const q = [];
        for (let i = 0; i < v.length; i += 3) q.push(P(v[i], v[i + 1], v[i + 2]));
        const F = this.faces;
        for (let i = 0; i < F.length; i += 3) {
          const a = F[i] * 3, b = F[i + 1] * 3, c = F[i + 2] * 3;
          const pa = q[F[i]], pb = q[F[i + 1]], pc = q[F[i + 2]];
          // A ghost shows its front faces only (screen y points down: front faces turn clockwise).
          if (!shade && (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0]) > 0) continue;
          let tone = 1;
          if (shade) {
            const u = [v[b] - v[a], v[b + 1] - v[a + 1], v[b + 2] - v[a + 2]];
            const t = [v[c] - v[a], v[c + 1] - v[a + 1], v[c + 2] - v[a + 2]];
            const n = [u[1] * t[2] - u[2] * t[1], u[2] * t[0] - u[0] * t[2], u[0] * t[1] - u[1] * t[0]];
            const len = Math.hypot(n[0], n[1], n[2]) || 1;
            tone = 0.45 + 0.55 * Math.abs((n[0] * light[0] + n[1] * light[1] + n[2] * light[2]) / len);
          }
          into.push([
            (pa[2] + pb[2] + pc[2]) / 3,
            () => {
              ctx.beginPath();
              ctx.moveTo(pa[0], pa[1]);
              ctx.lineTo(pb[0], pb[1]);
              ctx.lineTo(pc[0], pc[1]);
              ctx.closePath();
              ctx.globalAlpha = alpha;
              ctx.fillStyle = shade ? `rgb(${fill.map((x) => Math.round(x * tone)).join(",")})` : fill;
              ctx.fill();
            },
          ]);
        }
      };
      // The base: the truth, or with no truth (a live session) the best mode. Translucent, so that
      // what lies behind it shows faintly; the modes are ghosts over it, opaque as they weigh.
      const modes = f.modes || (f.pose ? [[1, ...f.pose]] : []);
      if (ep.truth) addMesh(ep.truth, [150, 162, 178], 0.8, true, items);
      else if (modes.length) addMesh(modes[0].slice(1), [232, 114, 12], 0.75, true, items);
      modes.forEach((m, i) => {
        if (!ep.truth && i === 0) return;
        const colour = ep.truth ? MODE_COLOURS[i % MODE_COLOURS.length] : MODE_COLOURS[1 + ((i - 1) % 7)];
        addMesh(m.slice(1), colour, 0.05 + 0.25 * m[0], false, ghosts);
      });
      const line = (a, b, colour, width, dash, into = items) => {
        const pa = P(a[0], a[1], a[2]), pb = P(b[0], b[1], b[2]);
        into.push([
          (pa[2] + pb[2]) / 2,
          () => {
            ctx.globalAlpha = 1;
            ctx.strokeStyle = colour;
            ctx.lineWidth = width;
            ctx.setLineDash(dash || []);
            ctx.beginPath();
            ctx.moveTo(pa[0], pa[1]);
            ctx.lineTo(pb[0], pb[1]);
            ctx.stroke();
            ctx.setLineDash([]);
          },
        ]);
      };
      const dot = (p, colour, r, ring) => {
        const q = P(p[0], p[1], p[2]);
        overlay.push([
          q[2] - 1e-6,
          () => {
            // Behind the object's centre: fainter, as seen through it.
            ctx.globalAlpha = q[2] > 0 ? 0.45 : 1;
            ctx.beginPath();
            ctx.arc(q[0], q[1], r, 0, 2 * Math.PI);
            if (ring) {
              ctx.strokeStyle = colour;
              ctx.lineWidth = 2;
              ctx.stroke();
            } else {
              ctx.fillStyle = colour;
              ctx.fill();
            }
          },
        ]);
      };
      const m = (c) => c.map((x) => x * unit);
      // A miss is drawn from its origin to just past the object's centre, where it went by.
      ep.misses.slice(0, f.misses).forEach((r) => {
        const o = m(r.slice(0, 3)), d = r.slice(3, 6).map((x) => x / 1e4);
        const along = d.reduce((acc, dk, k) => acc + dk * (this.centre[k] - o[k]), 0);
        const reach = Math.max(along, 0) + this.radius * 0.6;
        line(o, o.map((x, k) => x + reach * d[k]), "#9a9a9a", 1.2, [5, 4]);
      });
      if (f.candidates) {
        const s = f.candidates.map((c) => c[6]);
        const lo = Math.min(...s), hi = Math.max(...s);
        f.candidates.forEach((c) => line(m(c.slice(0, 3)), m(c.slice(3, 6)), viridis(hi > lo ? (c[6] - lo) / (hi - lo) : 0.5), 1.3));
      }
      if (f.ray) line(m(f.ray.slice(0, 3)), m(f.ray.slice(3, 6)), "#e0201b", 3.5, null, overlay);
      const outliers = new Set(f.outliers || []);
      const falses = new Set(ep.false || []);
      ep.contacts.slice(0, f.contacts).forEach((c, i) => {
        const p = m(c);
        const newest = i === f.contacts - 1 && f.ray;
        dot(p, falses.has(i) ? "#d62728" : "#111111", newest ? 5 : 3.5, false);
        if (outliers.has(i)) dot(p, "#d62728", 8, true);
      });
      items.sort((a, b) => b[0] - a[0]);
      ghosts.sort((a, b) => b[0] - a[0]);
      overlay.sort((a, b) => b[0] - a[0]);
      for (const layer of [items, ghosts, overlay]) for (const [, paint] of layer) paint();
      ctx.globalAlpha = 1;
      this.canvas.dataset.contacts = String(f.contacts);
    }

    _describe() {
      const f = this.frame, ep = this.episode;
      const rows = [];
      const add = (k, v) => rows.push(el("dt", {}, k), el("dd", {}, v));
      const total = ep.frames.length ? ep.frames[ep.frames.length - 1].contacts : 0;
      this.label.textContent = ep.truth ? `touch ${f.contacts} of ${total}` : `${f.contacts} contacts`;
      add("contacts", String(f.contacts));
      add("missed rays", String(f.misses));
      if (f.rotation_deg !== undefined) add("rotation error", `${fmt(f.rotation_deg)}°` + (f.floor_deg !== undefined ? ` (floor ${fmt(f.floor_deg)}°)` : ""));
      if (f.position_mm !== undefined) add("position error", `${fmt(f.position_mm)} mm`);
      if (f.confidence !== undefined) add("confidence", fmt(f.confidence, 3));
      if (f.modes) {
        // Each mode's weight beside a swatch of its ghost's colour.
        const colourOf = (i) => (ep.truth ? MODE_COLOURS[i % MODE_COLOURS.length] : i === 0 ? MODE_COLOURS[0] : MODE_COLOURS[1 + ((i - 1) % 7)]);
        const items = f.modes.map((m, i) => el("span", { class: "at-mode" }, el("span", { class: "sw", style: `background:${colourOf(i)}` }), fmt(m[0], 3)));
        add("modes (weight)", el("span", {}, ...items));
      }
      if (f.ray) add("chosen ray", `${f.criterion} score ${f.score}` + (f.hit_probability !== undefined ? `, hits with p ${fmt(f.hit_probability)}` : "") + (f.fallback ? " (random fallback)" : ""));
      else if (ep.truth) add("chosen ray", "none: the first touches are random");
      if (f.outliers) add("likely false contacts", f.outliers.map((i) => i + 1).join(", "));
      if ((ep.false || []).some((i) => i < f.contacts)) add("false contacts (simulated)", ep.false.filter((i) => i < f.contacts).map((i) => i + 1).join(", "));
      const dl = el("dl", { class: "at-numbers" }, ...rows);
      dl.dataset.contacts = String(f.contacts);
      this.info.replaceChildren(...(this.options.title ? [el("h3", {}, this.options.title)] : []), dl);
    }

    _trackChart() {
      const frames = this.episode.frames;
      if (!frames.length || frames[0].rotation_deg === undefined) {
        this.track.replaceChildren();
        this.trackChart = null;
        return;
      }
      const series = [
        { name: "rotation error (deg)", colour: "#1f77b4", points: frames.map((f) => ({ x: f.contacts, y: Math.max(f.rotation_deg, 1e-3), tip: `touch ${f.contacts}: ${fmt(f.rotation_deg)}°` })) },
      ];
      if (frames[0].floor_deg !== undefined)
        series.push({ name: "floor (deg)", colour: "#7f7f7f", dash: "4 3", points: frames.map((f) => ({ x: f.contacts, y: Math.max(f.floor_deg, 1e-3), tip: `floor ${fmt(f.floor_deg)}°` })) });
      this.trackChart = AT.chart(this.track, { title: "rotation error", width: 320, height: 170, x: { label: "touches" }, y: { label: "deg", log: true }, series });
      if (frames[0].confidence !== undefined)
        this.confChart = AT.chart(this.track, { width: 320, height: 150, append: true, title: "confidence", x: { label: "touches" }, y: { label: "", min: 0, max: 1 }, series: [{ name: "confidence", colour: "#e8720c", points: frames.map((f) => ({ x: f.contacts, y: f.confidence, tip: `touch ${f.contacts}: ${fmt(f.confidence, 3)}` })) }], hlines: [{ y: 0.9, label: "0.9" }] });
      else this.confChart = null;
    }

    _markTrack() {
      for (const c of [this.trackChart, this.confChart]) if (c) c.mark(this.frame.contacts);
    }
  }
  AT.Scene = Scene;

  // --- charts -------------------------------------------------------------------------------

  const SVG = "http://www.w3.org/2000/svg";
  const svg = (tag, attrs) => {
    const node = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
    return node;
  };

  function ticks(lo, hi, log) {
    if (log) {
      const out = [];
      for (let e = Math.floor(Math.log10(lo)); e <= Math.ceil(Math.log10(hi)); e++)
        for (const m of [1, 2, 5]) {
          const v = m * 10 ** e;
          if (v >= lo * 0.999 && v <= hi * 1.001) out.push(v);
        }
      return out;
    }
    const step = 10 ** Math.floor(Math.log10((hi - lo) / 4 || 1));
    const k = [1, 2, 5, 10].find((m) => (hi - lo) / (m * step) <= 6) * step;
    const out = [];
    for (let v = Math.ceil(lo / k) * k; v <= hi + 1e-9; v += k) out.push(Math.round(v * 1e6) / 1e6);
    return out;
  }

  /**
   * A line chart (points with an interval band) or a bar chart, in SVG, with hover tips.
   * spec: {title, width, height, x: {label, min, max}, y: {label, log, min, max},
   *        series: [{name, colour, dash, points: [{x, y, lo, hi, tip, onclick}]}],
   *        bars: [{x0, x1, y, lo, hi, label, tip, opacity}], hlines/vlines: [{y|x, label}], diagonal}
   * Returns {svg, mark(x)}: mark draws a vertical cursor at x.
   */
  AT.chart = function (container, spec) {
    const W = spec.width || 460, H = spec.height || 280, L = 52, R = 12, B = 38;
    // The legend in rows above the plot, wrapped to its width.
    const entries = [];
    let row = 0, at = L;
    for (const s of spec.series || []) {
      if (s.legend === false) continue;
      const width = 34 + 6.2 * s.name.length;
      if (at + width > W - R && at > L) (row += 1), (at = L);
      entries.push([s, at, row]);
      at += width;
    }
    const top = spec.title ? 22 : 6;
    const T = top + (entries.length ? (row + 1) * 14 : 0) + 8;
    const root = svg("svg", { width: W, height: H, viewBox: `0 0 ${W} ${H}`, class: "at-chart", role: "img" });
    if (spec.title) {
      const t = svg("text", { x: L, y: 16, class: "at-title" });
      t.textContent = spec.title;
      root.append(t);
      root.setAttribute("aria-label", spec.title);
    }
    const xs = [], ys = [];
    for (const s of spec.series || [])
      for (const p of s.points) {
        if (!Number.isFinite(p.y)) continue;
        xs.push(p.x);
        ys.push(p.y, p.lo ?? p.y, p.hi ?? p.y);
      }
    for (const b of spec.bars || []) xs.push(b.x0, b.x1), ys.push(0, b.y);
    // A reference line is inside the plot, clear of the legend above it.
    for (const hl of spec.hlines || []) ys.push(hl.y);
    const log = !!spec.y.log;
    const pos = ys.filter((v) => Number.isFinite(v) && (!log || v > 0));
    let ylo = spec.y.min ?? Math.min(...pos), yhi = spec.y.max ?? Math.max(...pos);
    if (log) {
      // Whole decades below, a little headroom above.
      ylo = Math.max(10 ** Math.floor(Math.log10(ylo)), 1e-4);
      yhi = yhi * 1.3;
    } else if (spec.y.min === undefined) {
      ylo = Math.min(0, ylo);
    }
    if (!(yhi > ylo)) yhi = ylo + 1;
    let xlo = spec.x.min ?? Math.min(...xs), xhi = spec.x.max ?? Math.max(...xs);
    if (!(xhi > xlo)) xhi = xlo + 1;
    const X = (x) => L + ((x - xlo) / (xhi - xlo)) * (W - L - R);
    const Y = (y) => {
      const f = log ? (Math.log10(Math.max(y, ylo)) - Math.log10(ylo)) / (Math.log10(yhi) - Math.log10(ylo)) : (y - ylo) / (yhi - ylo);
      return H - B - f * (H - B - T);
    };
    const axis = svg("g", { class: "at-axis" });
    axis.append(svg("line", { x1: L, y1: H - B, x2: W - R, y2: H - B }), svg("line", { x1: L, y1: T, x2: L, y2: H - B }));
    for (const v of ticks(ylo, yhi, log)) {
      axis.append(svg("line", { x1: L, x2: W - R, y1: Y(v), y2: Y(v), class: "at-grid" }));
      const t = svg("text", { x: L - 4, y: Y(v) + 3, "text-anchor": "end" });
      t.textContent = String(v);
      axis.append(t);
    }
    for (const v of ticks(xlo, xhi, false)) {
      const t = svg("text", { x: X(v), y: H - B + 13, "text-anchor": "middle" });
      t.textContent = String(v);
      axis.append(t);
    }
    const xl = svg("text", { x: (L + W - R) / 2, y: H - 6, "text-anchor": "middle", class: "at-label" });
    xl.textContent = spec.x.label || "";
    const yl = svg("text", { x: 12, y: (T + H - B) / 2, "text-anchor": "middle", class: "at-label", transform: `rotate(-90 12 ${(T + H - B) / 2})` });
    yl.textContent = spec.y.label || "";
    axis.append(xl, yl);
    root.append(axis);
    if (spec.diagonal) root.append(svg("line", { x1: X(0), y1: Y(0), x2: X(1), y2: Y(1), class: "at-diagonal" }));
    const hover = (node, text, onclick) => {
      node.addEventListener("mousemove", (e) => showTip(e, text));
      node.addEventListener("mouseleave", hideTip);
      if (onclick) {
        node.style.cursor = "pointer";
        node.addEventListener("click", onclick);
      }
    };
    for (const b of spec.bars || []) {
      const rect = svg("rect", { x: X(b.x0) + 1, width: Math.max(X(b.x1) - X(b.x0) - 2, 1), y: Y(b.y), height: Math.max(Y(ylo) - Y(b.y), 0), class: "at-bar", "fill-opacity": b.opacity ?? 0.8 });
      hover(rect, b.tip);
      root.append(rect);
      if (b.lo !== undefined) root.append(svg("line", { x1: (X(b.x0) + X(b.x1)) / 2, x2: (X(b.x0) + X(b.x1)) / 2, y1: Y(b.lo), y2: Y(b.hi), class: "at-whisker" }));
      if (b.label !== undefined) {
        const t = svg("text", { x: (X(b.x0) + X(b.x1)) / 2, y: Math.min(Y(b.hi ?? b.y), Y(b.y)) - 3, "text-anchor": "middle", class: "at-count" });
        t.textContent = b.label;
        root.append(t);
      }
    }
    for (const hl of spec.hlines || []) {
      root.append(svg("line", { x1: L, x2: W - R, y1: Y(hl.y), y2: Y(hl.y), class: "at-ref" }));
      // Above its line, or below it where the line runs close under the legend.
      const above = Y(hl.y) - 3;
      const t = svg("text", { x: W - R - 2, y: above < T + 10 ? Y(hl.y) + 12 : above, "text-anchor": "end", class: "at-reflabel" });
      t.textContent = hl.label;
      root.append(t);
    }
    for (const vl of spec.vlines || []) {
      root.append(svg("line", { x1: X(vl.x), x2: X(vl.x), y1: T, y2: H - B, class: "at-ref" }));
      // Low on the line, clear of the bars' counts above.
      const t = svg("text", { x: X(vl.x) - 3, y: H - B - 5, "text-anchor": "end", class: "at-reflabel" });
      t.textContent = vl.label;
      root.append(t);
    }
    const groups = new Map();
    for (const s of spec.series || []) {
      const g = svg("g", { class: "at-series", "data-series": s.group || s.name });
      groups.set(s.group || s.name, [...(groups.get(s.group || s.name) || []), g]);
      const pts = s.points.filter((p) => Number.isFinite(p.y));
      if (s.band !== false && pts.some((p) => p.lo !== undefined)) {
        const band = pts.map((p) => `${X(p.x)},${Y(p.hi)}`).concat(pts.slice().reverse().map((p) => `${X(p.x)},${Y(p.lo)}`));
        g.append(svg("polygon", { points: band.join(" "), fill: s.colour, "fill-opacity": 0.12, stroke: "none" }));
      }
      if (s.line !== false)
        g.append(svg("polyline", { points: pts.map((p) => `${X(p.x)},${Y(p.y)}`).join(" "), fill: "none", stroke: s.colour, "stroke-width": s.width || 2, "stroke-dasharray": s.dash || "", "stroke-opacity": s.opacity ?? 1 }));
      for (const p of pts) {
        const c = svg("circle", { cx: X(p.x), cy: Y(p.y), r: s.pointRadius ?? spec.pointRadius ?? 3.5, fill: s.colour, class: "at-point", "fill-opacity": s.line === false ? 0.7 : 1 });
        if (p.id) c.dataset.run = p.id;
        hover(c, `${s.name}: ${p.tip}`, p.onclick);
        g.append(c);
      }
      root.append(g);
    }
    // A legend entry shows or hides its series (and the floor or band that goes with it).
    for (const [s, x, r] of entries) {
      const y = top + 6 + r * 14;
      const item = svg("g", { class: "at-legend-item", role: "button", tabindex: "0" });
      item.append(svg("rect", { x: x - 2, y: y - 7, width: 30 + 6.2 * s.name.length, height: 13, fill: "transparent" }));
      item.append(svg("line", { x1: x, x2: x + 18, y1: y, y2: y, stroke: s.colour, "stroke-width": 2, "stroke-dasharray": s.dash || "" }));
      const t = svg("text", { x: x + 22, y: y + 4, class: "at-legend-text" });
      t.textContent = s.name;
      item.append(t);
      const toggle = () => {
        const off = item.classList.toggle("at-off");
        for (const g of groups.get(s.group || s.name) || []) g.style.display = off ? "none" : "";
      };
      item.addEventListener("click", toggle);
      item.addEventListener("keydown", (e) => (e.key === "Enter" ? toggle() : null));
      root.append(item);
    }
    const cursor = svg("line", { y1: T, y2: H - B, class: "at-cursor", visibility: "hidden" });
    root.append(cursor);
    if (spec.append) container.append(root);
    else container.replaceChildren(root);
    return {
      svg: root,
      mark(x) {
        cursor.setAttribute("x1", X(x));
        cursor.setAttribute("x2", X(x));
        cursor.setAttribute("visibility", "visible");
      },
    };
  };

  // --- sortable tables ----------------------------------------------------------------------

  /** The number a cell sorts by: its first number (percent signs and units ignored), else its text. */
  function key(cell) {
    const text = cell.dataset.sort ?? cell.textContent.trim();
    const m = text.match(/^[^\d+\-–]*([+\-]?\d+(?:\.\d+)?(?:e[+\-]?\d+)?)/i);
    return m ? [0, parseFloat(m[1]), text] : [1, 0, text];
  }
  AT.sortable = function (table) {
    const head = table.tHead;
    if (!head) return;
    [...head.rows[0].cells].forEach((th, col) => {
      th.classList.add("at-sortable");
      th.setAttribute("tabindex", "0");
      th.title = "sort by this column";
      const sort = () => {
        const down = th.getAttribute("aria-sort") === "ascending";
        for (const other of head.rows[0].cells) other.removeAttribute("aria-sort");
        th.setAttribute("aria-sort", down ? "descending" : "ascending");
        const body = table.tBodies[0];
        const rows = [...body.rows].map((r, i) => [key(r.cells[col]), i, r]);
        rows.sort((a, b) => {
          const [ka, kb] = [a[0], b[0]];
          let d = ka[0] - kb[0] || (ka[0] === 0 ? ka[1] - kb[1] : ka[2].localeCompare(kb[2]));
          if (down) d = -d;
          return d || a[1] - b[1];
        });
        body.append(...rows.map((r) => r[2]));
      };
      th.addEventListener("click", sort);
      th.addEventListener("keydown", (e) => (e.key === "Enter" ? sort() : null));
    });
  };
})();
