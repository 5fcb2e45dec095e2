// glvol gallery page (thesis Ch. 8, Figs. 8.1-8.5): cover-flow and data-mountain browsing of the
// thumbnails, selection, and (with `glvol gallery serve`) combined renders and scene export.
// Data: window.GALLERY (gallery-data.js); window.GLVOL_SERVER (mode.js) is true when served.
(function () {
  "use strict";
  const G = window.GALLERY;
  const SERVER = window.GLVOL_SERVER === true;
  const entries = G.entries;
  const $ = (id) => document.getElementById(id);
  const state = { current: 0, layout: "cover", selected: new Set(), scene: null };

  function el(tag, attrs, text) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
    if (text !== undefined) node.textContent = text;
    return node;
  }

  function figure(e, i) {
    const fig = el("figure", { class: "item", "data-id": e.id, "data-index": String(i) });
    const img = el("img", { src: e.thumbnail, alt: e.label, width: String(G.view.size), height: String(G.view.size),
                            draggable: "false" });
    fig.append(img, el("span", { class: "kind" }, e.kind.toUpperCase()), el("figcaption", {}, e.label));
    return fig;
  }

  // ---- cover flow ---------------------------------------------------------------------------
  const cover = $("coverflow");
  const coverItems = entries.map((e, i) => {
    const fig = figure(e, i);
    fig.addEventListener("click", () => (i === state.current ? toggle(i) : show(i)));
    cover.append(fig);
    return fig;
  });

  function layoutCover() {
    const w = coverItems.length ? coverItems[0].offsetWidth || 160 : 160;
    coverItems.forEach((fig, i) => {
      const d = i - state.current;
      const a = Math.abs(d);
      const x = d === 0 ? 0 : Math.sign(d) * (0.62 * w + (a - 1) * 0.32 * w);
      const turn = d === 0 ? 0 : -Math.sign(d) * 55;
      fig.style.transform = `translateX(-50%) translateX(${x}px) translateZ(${d === 0 ? 0 : -140}px) rotateY(${turn}deg)`;
      fig.style.zIndex = String(100 - a);
      fig.style.opacity = a > 6 ? "0" : "1";
      fig.style.pointerEvents = a > 6 ? "none" : "auto";
    });
  }

  // ---- data mountain ------------------------------------------------------------------------
  const plane = $("plane");
  const storeKey = "glvol-mountain:" + G.created + ":" + entries.length;
  function initialPositions() {
    // rows by kind (each source's initial TFs, then OR, then AND), spread over the plane
    // (a group of more than PER_ROW wraps onto further rows)
    const PER_ROW = 6;
    const groups = {};
    entries.forEach((e, i) => {
      const key = e.kind === "initial" ? "initial:" + e.layers[0].volume : e.kind;
      (groups[key] = groups[key] || []).push(i);
    });
    const rows = [];
    for (const members of Object.values(groups)) {
      for (let k = 0; k < members.length; k += PER_ROW) rows.push(members.slice(k, k + PER_ROW));
    }
    const pos = new Array(entries.length);
    rows.forEach((row, r) => row.forEach((i, c) => {
      pos[i] = [8 + (84 * (c + 0.5)) / row.length, 8 + (86 * (r + 0.5)) / rows.length];
    }));
    return pos;
  }
  let positions = initialPositions();
  try {
    const saved = JSON.parse(window.localStorage.getItem(storeKey) || "null");
    if (Array.isArray(saved) && saved.length === entries.length) positions = saved;
  } catch (err) { /* no storage (file:// in some browsers): the initial layout */ }

  const mountainItems = entries.map((e, i) => {
    const fig = figure(e, i);
    plane.append(fig);
    let start = null;
    fig.addEventListener("pointerdown", (ev) => {
      start = { x: ev.clientX, y: ev.clientY, moved: false };
      fig.setPointerCapture(ev.pointerId);
      fig.classList.add("dragging");
    });
    fig.addEventListener("pointermove", (ev) => {
      if (!start) return;
      if (Math.abs(ev.clientX - start.x) + Math.abs(ev.clientY - start.y) > 4) start.moved = true;
      if (!start.moved) return;
      const box = plane.getBoundingClientRect();
      positions[i] = [Math.min(97, Math.max(3, (100 * (ev.clientX - box.left)) / box.width)),
                      Math.min(95, Math.max(5, (100 * (ev.clientY - box.top)) / box.height))];
      place(i);
    });
    fig.addEventListener("pointerup", () => {
      fig.classList.remove("dragging");
      if (start && !start.moved) (i === state.current ? toggle(i) : show(i));
      else if (start) save();
      start = null;
    });
    return fig;
  });
  function place(i) {
    const [x, y] = positions[i];
    const fig = mountainItems[i];
    fig.style.left = x + "%";
    fig.style.top = y + "%";
    fig.style.zIndex = String(Math.round(y * 10));
  }
  function save() {
    try { window.localStorage.setItem(storeKey, JSON.stringify(positions)); } catch (err) { /* not kept */ }
  }
  mountainItems.forEach((_, i) => place(i));

  function nearest(dx, dy) {
    // the closest thumbnail in the direction (dx, dy) on the plane, or the current one
    const [x0, y0] = positions[state.current];
    let best = state.current, bestScore = Infinity;
    positions.forEach(([x, y], i) => {
      const along = (x - x0) * dx + (y - y0) * dy;
      if (i === state.current || along <= 0.5) return;
      const across = Math.abs((x - x0) * dy - (y - y0) * dx);
      const score = along + 2 * across;
      if (score < bestScore) { bestScore = score; best = i; }
    });
    return best;
  }

  // ---- current, selection, details ----------------------------------------------------------
  function show(i) {
    if (!entries.length) return;
    state.current = Math.max(0, Math.min(entries.length - 1, i));
    coverItems.forEach((f, k) => f.classList.toggle("current", k === state.current));
    mountainItems.forEach((f, k) => f.classList.toggle("current", k === state.current));
    layoutCover();
    const e = entries[state.current];
    $("current-label").textContent = `${state.current + 1} / ${entries.length}: ${e.label}`;
    $("current-info").textContent = e.info;
    $("current-scene").href = e.scene;
    $("current-tf").href = e.tf;
    $("toggle-select").textContent = state.selected.has(e.id) ? "Deselect" : "Select for combining";
  }
  function toggle(i) {
    const id = entries[i].id;
    if (state.selected.has(id)) state.selected.delete(id); else state.selected.add(id);
    [coverItems[i], mountainItems[i]].forEach((f) => f.classList.toggle("selected", state.selected.has(id)));
    $("selected").textContent = state.selected.size ? [...state.selected].join(", ")
                                                    : "none (the current thumbnail is used)";
    show(state.current);
  }
  $("toggle-select").addEventListener("click", () => toggle(state.current));

  function setLayout(name) {
    state.layout = name;
    $("coverflow").hidden = name !== "cover";
    $("mountain").hidden = name !== "mountain";
    $("tab-cover").setAttribute("aria-pressed", String(name === "cover"));
    $("tab-mountain").setAttribute("aria-pressed", String(name === "mountain"));
    document.body.dataset.layout = name;
    layoutCover();
  }
  $("tab-cover").addEventListener("click", () => setLayout("cover"));
  $("tab-mountain").addEventListener("click", () => setLayout("mountain"));

  document.addEventListener("keydown", (ev) => {
    const t = ev.target;
    if (t && (t.tagName === "INPUT" || t.tagName === "TEXTAREA" || t.tagName === "SELECT")) return;
    const moves = state.layout === "cover"
      ? { ArrowRight: () => state.current + 1, ArrowLeft: () => state.current - 1 }
      : { ArrowRight: () => nearest(1, 0), ArrowLeft: () => nearest(-1, 0),
          ArrowDown: () => nearest(0, 1), ArrowUp: () => nearest(0, -1) };
    moves.Home = () => 0;
    moves.End = () => entries.length - 1;
    if (moves[ev.key]) { ev.preventDefault(); show(moves[ev.key]()); return; }
    if ((ev.key === "Enter" || ev.key === " ") && t && t.tagName !== "BUTTON" && t.tagName !== "A") {
      ev.preventDefault(); toggle(state.current);
    }
  });
  let touchX = null;  // swipe on phones
  cover.addEventListener("touchstart", (ev) => { touchX = ev.touches[0].clientX; }, { passive: true });
  cover.addEventListener("touchend", (ev) => {
    if (touchX === null) return;
    const dx = ev.changedTouches[0].clientX - touchX;
    if (Math.abs(dx) > 30) show(state.current + (dx < 0 ? 1 : -1));
    touchX = null;
  });
  window.addEventListener("resize", layoutCover);

  // ---- combine, render, export (server) -----------------------------------------------------
  const outputs = { opacity: (v) => Number(v).toFixed(1), azimuth: (v) => v + "°", elevation: (v) => v + "°" };
  for (const [id, fmt] of Object.entries(outputs)) {
    $(id).addEventListener("input", () => { $(id + "-out").textContent = fmt($(id).value); });
  }
  function request() {
    const chosen = state.selected.size ? [...state.selected] : [entries[state.current].id];
    const body = { entries: chosen, opacity: Number($("opacity").value), azimuth: Number($("azimuth").value),
                   elevation: Number($("elevation").value), size: Math.max(G.view.size, 256),
                   step_factor: G.view.step_factor };
    if ($("recolor").checked) body.color = $("color").value;
    return body;
  }
  let pending = 0;
  async function render() {
    const status = $("render-status");
    const ticket = ++pending;
    status.classList.remove("error");
    status.textContent = "rendering…";
    try {
      const body = request();
      const reply = await fetch("api/render", { method: "POST", headers: { "Content-Type": "application/json" },
                                                body: JSON.stringify(body) });
      const data = await reply.json();
      if (ticket !== pending) return;  // a newer request is under way
      if (!reply.ok) throw new Error(data.error || reply.statusText);
      const img = $("result");
      img.src = data.image;
      img.hidden = false;
      img.dataset.entries = body.entries.join(",");
      state.scene = data.scene;
      $("export").disabled = false;
      status.textContent = `rendered in ${data.ms} ms` + (data.log.length ? ` (${data.log.join("; ")})` : "");
    } catch (err) {
      if (ticket !== pending) return;
      status.classList.add("error");
      status.textContent = "render failed: " + err.message;
    }
  }
  function exportScene() {
    if (!state.scene) return;
    const url = URL.createObjectURL(new Blob([state.scene], { type: "text/plain" }));
    const a = el("a", { href: url, download: "gallery_scene.toml" });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 1000);
  }
  if (SERVER) {
    $("server-note").textContent = "Select thumbnails (Enter, Space or a click on the current one), adjust, render.";
    $("render").addEventListener("click", render);
    $("export").addEventListener("click", exportScene);
    for (const id of ["opacity", "azimuth", "elevation", "recolor", "color"]) {
      $(id).addEventListener("change", () => { if (state.scene) render(); });
    }
  } else {
    $("server-note").textContent = "This is the static page: run  glvol gallery serve DIR  to combine thumbnails, " +
                                   "adjust opacity and colour, rotate and export.";
    for (const id of ["render", "export", "opacity", "azimuth", "elevation", "recolor", "color"]) $(id).disabled = true;
  }

  // ---- analysis notes -----------------------------------------------------------------------
  $("summary").textContent = `${entries.length} thumbnails from ${G.sources.map((s) => s.name).join(", ")}` +
                             ` (${G.view.size} px, step factor ${G.view.step_factor})`;
  $("sources").textContent = G.sources.map((s) => s.summary).join("\n");
  for (const d of G.dropped) $("dropped").append(el("li", {}, d.reason));
  if (!G.dropped.length) $("dropped").append(el("li", {}, "none"));
  for (const m of G.messages) $("messages").append(el("li", {}, m));

  setLayout("cover");
  show(0);
  if (!entries.length) $("current-label").textContent = "no structure found: no thumbnails";
})();
