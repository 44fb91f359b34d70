// The configuration viewer: linear half-float images from the server, tone-mapped here.
// One shared state (exposure, zoom, centre, large pane, difference mode) drives every canvas.
"use strict";
(function () {
  const root = document.getElementById("viewer");
  if (!root) return;
  // The error images and which of them are display-referred: configuration/vocabulary.py, via the page.
  const DISPLAY_REFERRED = new Set(JSON.parse(root.dataset.displayReferred));
  const DIFF_MODES = ["", ...JSON.parse(root.dataset.errorImages)];
  // Each error image's scale and colour bar (configuration/vocabulary.py's ERROR_IMAGE_SCALES, via the page).
  const LEGENDS = JSON.parse(root.dataset.legends);
  const EV_STEP = 0.5;

  const HALF = (function () {
    const table = new Float32Array(65536);
    for (let h = 0; h < 65536; h++) {
      const sign = h & 0x8000 ? -1 : 1;
      const exponent = (h >> 10) & 0x1f;
      const fraction = h & 0x3ff;
      if (exponent === 0) table[h] = sign * Math.pow(2, -14) * (fraction / 1024);
      else if (exponent === 31) table[h] = fraction ? 0 : sign * 65504;
      else table[h] = sign * Math.pow(2, exponent - 15) * (1 + fraction / 1024);
    }
    return table;
  })();

  const state = { ev: 0, zoom: 1, cx: 0, cy: 0, large: 0, diff: "" };
  const images = new Map(); // sha -> {w, h, data: Float32Array}
  let panes = [];
  let autoEv = 0; // the server's: the exposure the shot's thumbnails are made at
  let width = +root.dataset.width, height = +root.dataset.height;
  const large = document.getElementById("large");
  const canvases = Array.from(document.querySelectorAll(".pane-canvas"));
  const exposure = document.getElementById("exposure");

  async function load(sha) {
    if (images.has(sha)) return images.get(sha);
    const response = await fetch(`/objects/${sha}.f16`);
    if (!response.ok) throw new Error(`image ${sha}: ${response.status}`);
    const w = +response.headers.get("X-Width"), h = +response.headers.get("X-Height");
    const half = new Uint16Array(await response.arrayBuffer());
    const data = new Float32Array(half.length);
    for (let i = 0; i < half.length; i++) data[i] = HALF[half[i]];
    const image = { w, h, data };
    images.set(sha, image);
    return image;
  }

  function srgb(v) {
    if (!(v > 0)) return 0;
    if (v >= 1) return 255;
    return Math.round(255 * (v <= 0.0031308 ? 12.92 * v : 1.055 * Math.pow(v, 1 / 2.4) - 0.055));
  }

  // What pane i shows now: its image, or (difference mode, a model pane) its error image.
  function shown(i) {
    const pane = panes[i];
    if (i > 0 && state.diff && pane.diffs) return { sha: pane.diffs[state.diff], display: DISPLAY_REFERRED.has(state.diff) };
    return { sha: pane.object, display: false };
  }

  const toneMapped = new Map(); // sha|gain -> offscreen canvas
  function offscreen(i) {
    const { sha, display } = shown(i);
    const image = images.get(sha);
    if (!image) return null;
    const gain = display ? 1 : Math.pow(2, state.ev);
    const key = `${sha}|${gain}`;
    if (toneMapped.has(key)) return toneMapped.get(key);
    const canvas = document.createElement("canvas");
    canvas.width = image.w; canvas.height = image.h;
    const context = canvas.getContext("2d");
    const pixels = context.createImageData(image.w, image.h);
    const out = pixels.data, data = image.data;
    for (let p = 0, q = 0; p < data.length; p += 3, q += 4) {
      if (display) {
        out[q] = Math.round(255 * Math.min(Math.max(data[p], 0), 1));
        out[q + 1] = Math.round(255 * Math.min(Math.max(data[p + 1], 0), 1));
        out[q + 2] = Math.round(255 * Math.min(Math.max(data[p + 2], 0), 1));
      } else {
        out[q] = srgb(data[p] * gain); out[q + 1] = srgb(data[p + 1] * gain); out[q + 2] = srgb(data[p + 2] * gain);
      }
      out[q + 3] = 255;
    }
    context.putImageData(pixels, 0, 0);
    if (toneMapped.size > 64) toneMapped.clear();
    toneMapped.set(key, canvas);
    return canvas;
  }

  function transform(canvas) {
    const fit = Math.min(canvas.width / width, canvas.height / height);
    const scale = fit * state.zoom;
    return { scale, tx: canvas.width / 2 - state.cx * scale, ty: canvas.height / 2 - state.cy * scale };
  }

  function draw(canvas, i) {
    const context = canvas.getContext("2d");
    context.setTransform(1, 0, 0, 1, 0, 0);
    context.fillStyle = "#000";
    context.fillRect(0, 0, canvas.width, canvas.height);
    const source = offscreen(i);
    if (source) {
      const { scale, tx, ty } = transform(canvas);
      context.imageSmoothingEnabled = false;
      context.setTransform(scale, 0, 0, scale, tx, ty);
      context.drawImage(source, 0, 0);
    }
    canvas.dataset.zoom = state.zoom.toFixed(4);
    canvas.dataset.cx = state.cx.toFixed(3);
    canvas.dataset.cy = state.cy.toFixed(3);
  }

  function redraw() {
    canvases.forEach((canvas, i) => draw(canvas, i));
    draw(large, state.large);
    large.dataset.pane = panes[state.large] ? panes[state.large].key : "";
    document.getElementById("large-label").textContent =
      `${state.large + 1}: ${panes[state.large] ? panes[state.large].label : ""}` +
      (state.large > 0 && state.diff ? ` (${LEGENDS[state.diff].label})` : "");
    document.querySelectorAll(".pane").forEach((el, i) => el.classList.toggle("active", i === state.large));
    exposure.value = state.ev;
    document.getElementById("ev-value").textContent = `${state.ev >= 0 ? "+" : ""}${state.ev.toFixed(1)} EV`;
    document.getElementById("diff").value = state.diff;
    drawLegend();
    root.dataset.ev = state.ev.toFixed(2);
    root.dataset.diff = state.diff;
    root.dataset.ready = "1";
  }

  function legendNumber(legend, value) {
    if (!legend.percent) return value.toPrecision(2);
    const percent = 100 * value;
    if (percent === 0) return "0%";
    return `${percent > 0 && legend.low < 0 ? "+" : ""}${Math.abs(percent) >= 10 ? percent.toFixed(0) : percent.toPrecision(2)}%`;
  }

  // The legend of the error image on show: its colour bar as the viewer paints that image, and what its ends mean.
  function drawLegend() {
    const box = document.getElementById("legend");
    const legend = state.diff ? LEGENDS[state.diff] : null;
    box.hidden = !legend;
    if (!legend) return;
    const bar = document.getElementById("legend-bar");
    const context = bar.getContext("2d");
    const pixels = context.createImageData(bar.width, bar.height);
    // A linear image is painted through the exposure: value v shows as srgb(v * 2^ev), so white is 2^-ev.
    const high = legend.linear ? legend.high * Math.pow(2, -state.ev) : legend.high;
    for (let x = 0; x < bar.width; x++) {
      const t = x / (bar.width - 1);
      const colour = legend.linear ? [srgb(t), srgb(t), srgb(t)]
        : legend.colours[Math.min(legend.colours.length - 1, Math.round(t * (legend.colours.length - 1)))];
      for (let y = 0; y < bar.height; y++) {
        const q = 4 * (y * bar.width + x);
        pixels.data[q] = colour[0]; pixels.data[q + 1] = colour[1]; pixels.data[q + 2] = colour[2]; pixels.data[q + 3] = 255;
      }
    }
    context.putImageData(pixels, 0, 0);
    const low = legendNumber(legend, legend.low), top = legendNumber(legend, high);
    document.getElementById("legend-title").textContent = `${legend.label}: ${legend.quantity}`;
    document.getElementById("legend-low").textContent = legend.low < 0 ? `≤ ${low}` : low;
    document.getElementById("legend-mid").textContent = legendNumber(legend, (legend.low + high) / 2);
    document.getElementById("legend-high").textContent = `≥ ${top}`;
    document.getElementById("legend-means").textContent =
      `${legend.low < 0 ? "≤ " : ""}${low}: ${legend.low_means} · ≥ ${top}: ${legend.high_means}`;
    box.dataset.high = String(high);
  }

  function setExposure(ev) { state.ev = Math.round(Math.min(16, Math.max(-16, ev)) * 10) / 10; redraw(); }
  function setZoom(zoom) { state.zoom = Math.min(64, Math.max(0.25, zoom)); redraw(); }
  function fit() { state.zoom = 1; state.cx = width / 2; state.cy = height / 2; redraw(); }

  // The photograph's 99th percentile of luminance to white: the server's figure (web/images.py), which its
  // thumbnails are made with, so that the grid and the viewer agree.
  function autoExposure() { setExposure(autoEv); }

  function imagePoint(canvas, event) {
    const rect = canvas.getBoundingClientRect();
    const mx = (event.clientX - rect.left) * (canvas.width / rect.width);
    const my = (event.clientY - rect.top) * (canvas.height / rect.height);
    const { scale, tx, ty } = transform(canvas);
    return { mx, my, x: (mx - tx) / scale, y: (my - ty) / scale };
  }

  function readout(x, y) {
    const px = Math.floor(x), py = Math.floor(y);
    if (px < 0 || py < 0 || px >= width || py >= height) return;
    const lines = [`pixel (${px}, ${py})`];
    panes.forEach((pane, i) => {
      const image = images.get(pane.object);
      if (!image) return;
      const k = 3 * (py * image.w + px);
      const value = [0, 1, 2].map((c) => image.data[k + c].toPrecision(4)).join(", ");
      lines.push(`${i + 1} ${pane.label}: ${value}`);
    });
    document.getElementById("readout").textContent = lines.join("\n");
  }

  function attach(canvas) {
    canvas.addEventListener("wheel", (event) => {
      event.preventDefault();
      const before = imagePoint(canvas, event);
      state.zoom = Math.min(64, Math.max(0.25, state.zoom * (event.deltaY < 0 ? 1.25 : 0.8)));
      const fitScale = Math.min(canvas.width / width, canvas.height / height) * state.zoom;
      // Keep the image point under the pointer where it was.
      state.cx = before.x - (before.mx - canvas.width / 2) / fitScale;
      state.cy = before.y - (before.my - canvas.height / 2) / fitScale;
      redraw();
    }, { passive: false });
    let drag = null;
    canvas.addEventListener("mousedown", (event) => { drag = { x: event.clientX, y: event.clientY }; });
    window.addEventListener("mouseup", () => { drag = null; });
    canvas.addEventListener("mousemove", (event) => {
      const point = imagePoint(canvas, event);
      readout(point.x, point.y);
      if (!drag) return;
      const { scale } = transform(canvas);
      const rect = canvas.getBoundingClientRect();
      state.cx -= ((event.clientX - drag.x) * (canvas.width / rect.width)) / scale;
      state.cy -= ((event.clientY - drag.y) * (canvas.height / rect.height)) / scale;
      drag = { x: event.clientX, y: event.clientY };
      redraw();
    });
  }

  function bind() {
    exposure.addEventListener("input", () => setExposure(parseFloat(exposure.value)));
    document.getElementById("ev-up").addEventListener("click", () => setExposure(state.ev + EV_STEP));
    document.getElementById("ev-down").addEventListener("click", () => setExposure(state.ev - EV_STEP));
    document.getElementById("ev-auto").addEventListener("click", autoExposure);
    document.getElementById("zoom-in").addEventListener("click", () => setZoom(state.zoom * 1.5));
    document.getElementById("zoom-out").addEventListener("click", () => setZoom(state.zoom / 1.5));
    document.getElementById("zoom-fit").addEventListener("click", fit);
    document.getElementById("diff").addEventListener("change", (event) => { state.diff = event.target.value; redraw(); });
    canvases.forEach((canvas, i) => {
      attach(canvas);
      canvas.addEventListener("dblclick", () => { state.large = i; redraw(); });
    });
    attach(large);
    document.addEventListener("keydown", (event) => {
      const target = event.target;
      if (target.tagName === "SELECT" || (target.tagName === "INPUT" && target.type !== "range")) return;
      if (event.key >= "1" && event.key <= "9" && +event.key <= panes.length) { state.large = +event.key - 1; redraw(); }
      else if (event.key === "e") setExposure(state.ev + EV_STEP);
      else if (event.key === "E") setExposure(state.ev - EV_STEP);
      else if (event.key === "d" || event.key === "D") {
        state.diff = DIFF_MODES[(DIFF_MODES.indexOf(state.diff) + 1) % DIFF_MODES.length];
        redraw();
      } else if (event.key === "0") fit();
    });
  }

  async function start() {
    const response = await fetch(root.dataset.api);
    const data = await response.json();
    panes = data.panes;
    autoEv = data.auto_ev;
    width = data.width; height = data.height;
    const wanted = new Set();
    panes.forEach((pane) => {
      wanted.add(pane.object);
      if (pane.diffs) Object.values(pane.diffs).forEach((sha) => wanted.add(sha));
    });
    await Promise.all(Array.from(wanted, load));
    state.cx = width / 2; state.cy = height / 2;
    bind();
    autoExposure();
  }

  start().catch((error) => {
    root.dataset.error = String(error);
    document.getElementById("readout").textContent = `could not load the images: ${error}`;
  });
})();
