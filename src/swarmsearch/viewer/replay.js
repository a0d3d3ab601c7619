/* swarmsearch replay viewer: one self-contained page, no network.
 *
 * The data (see swarmsearch/viewer/pack.py) is a JSON block in the page.  The maps arrive as
 * 16-bit log codes, differenced along time and deflated; they are inflated with the browser's
 * DecompressionStream.  Step k shows the state after k steps (k = 0 the start) and the plan
 * decided at step k.
 *
 * API for tests and notebooks: window.replay (set when ready; the "replay-ready" event fires)
 *   replay.steps, replay.ready, replay.readyMs, replay.setStep(k), replay.state(),
 *   replay.play(), replay.pause(), replay.setLayer(i | name), replay.setOverlay(name, on),
 *   replay.cell(i, j), replay.events()
 */
(function () {
  "use strict";
  const DATA = JSON.parse(document.getElementById("replay-data").textContent);
  const RUNS = DATA.runs;
  const CODE_MAX = 65535;
  const UAV_COLOURS = ["#ff5050", "#ffa640", "#4dd86a", "#c07bff", "#c99a6b", "#ff7ad9",
                       "#d4d44a", "#3fd9e8"];
  const RUN_COLOURS = ["#5fb3ff", "#ff9f43"];
  const KIND_COLOURS = { true: "#39ff14", duplicate: "#ffd700", false: "#ff3030" };
  const REGION_COLOURS = [null, "rgba(255,159,28,0.30)", "rgba(46,196,182,0.30)", "rgba(199,125,255,0.26)"];
  const REGION_EDGES = [null, "#ff9f1c", "#2ec4b6", "#c77dff"];
  const REGION_NAMES = ["", "hp", "lp", "mp"];
  const LUT = DATA.colour.lut.map(h => [parseInt(h.slice(0, 2), 16), parseInt(h.slice(2, 4), 16),
                                        parseInt(h.slice(4, 6), 16)]);
  const [LOG_LO, LOG_HI] = DATA.colour.log_range;
  const STEPS = Math.max(...RUNS.map(r => r.steps));
  const NCLS = Math.max(...RUNS.map(r => r.n_classes));
  const CLASSES = RUNS[0].classes;
  const $ = id => document.getElementById(id);

  const view = { step: 0, layer: 0, playing: false, speed: 10, hover: null,
                 overlays: { regions: true, mask: true, threats: true, tracks: true, plans: true,
                             contacts: true, reports: true, truth: false } };

  // ------------------------------------------------------------------ decoding
  function b64bytes(s) {
    const bin = atob(s);
    const u = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) u[i] = bin.charCodeAt(i);
    return u;
  }
  async function inflate(s) {
    const ds = new DecompressionStream("deflate");
    const stream = new Blob([b64bytes(s)]).stream().pipeThrough(ds);
    return new Uint8Array(await new Response(stream).arrayBuffer());
  }
  async function decodeFrames(enc) {
    const raw = await inflate(enc.data);
    const dv = new DataView(raw.buffer, raw.byteOffset, raw.byteLength);
    const n = raw.byteLength / 2;
    const per = enc.shape.slice(1).reduce((a, b) => a * b, 1);
    const lut = new Float64Array(CODE_MAX + 1);
    const span = -enc.log_min / (CODE_MAX - 1);
    for (let q = 1; q <= CODE_MAX; q++) lut[q] = Math.pow(10, enc.log_min + (q - 1) * span);
    const out = new Float64Array(n);
    const acc = new Uint16Array(per);
    for (let f = 0, o = 0; o < n; f++) {
      for (let i = 0; i < per; i++, o++) {
        acc[i] = (acc[i] + dv.getUint16(2 * o, true)) & 0xffff;
        out[o] = lut[acc[i]];
      }
    }
    return out;
  }
  async function prepare(r) {
    r.P = await decodeFrames(r.tpm);
    r.Ppred = r.tpm_predicted ? await decodeFrames(r.tpm_predicted) : null;
    r.R = r.regions ? await inflate(r.regions.data) : null;
    r.per = r.nx * r.ny;
    r.byCell = new Map();
    for (const row of r.readings) {          // [step, uav, i, j, cls, value]
      const key = row[2] * r.ny + row[3];
      if (!r.byCell.has(key)) r.byCell.set(key, []);
      r.byCell.get(key).push(row);
    }
    r.eventSteps = new Set();
    for (const c of r.contacts) r.eventSteps.add(c.step);
    for (const e of r.rule_events) r.eventSteps.add(e.step);
    for (const s of (r.first_detected_step || [])) if (s !== null) r.eventSteps.add(s);
  }
  const P = (r, t, c, i, j) => r.P[((t * r.n_classes + c) * r.nx + i) * r.ny + j];
  const Ppred = (r, t, c, i, j) =>
    (r.Ppred && t >= 1) ? r.Ppred[(((t - 1) * r.n_classes + c) * r.nx + i) * r.ny + j] : null;
  function regionCode(r, t, c, i, j) {
    if (!r.R) return 0;
    const f = r.regions.index[t];
    return r.R[((f * r.n_classes + c) * r.nx + i) * r.ny + j];
  }
  function masked(r, t, c, i, j) {     // the simulator masks a contact's cell and its 8 neighbours
    for (const k of r.contacts) {
      if (k.step <= t && k.cls === c && Math.abs(k.cell[0] - i) <= 1 && Math.abs(k.cell[1] - j) <= 1) return true;
    }
    return false;
  }

  // ------------------------------------------------------------------ state
  const at = (arr, k) => (arr && arr.length ? arr[Math.min(k, arr.length - 1)] : null);
  function runState(r, k) {
    const s = Math.min(k, r.steps);
    const rule = at(r.rule_by_step, s);
    return {
      step: s, ended: k > r.steps, time_s: s * r.dt_s,
      declared: at(r.found_by_step, s), detected: at(r.detected_by_step, s),
      false_contacts: at(r.false_by_step, s), duplicates: at(r.duplicate_by_step, s),
      contacts: r.contacts.filter(c => c.step <= s).length, n_targets: r.n_targets,
      active_rule: rule !== null && rule >= 0 ? (r.rules[rule] || `rule ${rule}`) : null,
      plan_ms: s < r.steps ? at(r.plan_ms, s) : null,
      evaluations: s < r.steps ? at(r.evaluations, s) : null,
      utility: s < r.steps ? at(r.utility, s) : null,
      uavs_alive: r.uav_alive[s].reduce((a, b) => a + b, 0),
      planner: r.planner, scenario: r.scenario, seed: r.seed,
    };
  }
  function state() {
    const s = runState(RUNS[0], view.step);
    return Object.assign(s, {
      step: view.step, steps: STEPS, layer: CLASSES[view.layer], playing: view.playing,
      overlays: Object.assign({}, view.overlays), runs: RUNS.map(r => runState(r, view.step)),
    });
  }
  function cellInfo(i, j) {
    return { i, j, runs: RUNS.map(r => {
      if (i < 0 || j < 0 || i >= r.nx || j >= r.ny) return null;
      const s = Math.min(view.step, r.steps);
      const cls = [...Array(r.n_classes).keys()];
      const rd = (r.byCell.get(i * r.ny + j) || []).filter(x => x[0] <= s);
      return {
        p: cls.map(c => P(r, s, c, i, j)),
        predicted: cls.map(c => Ppred(r, s, c, i, j)),
        region: cls.map(c => REGION_NAMES[regionCode(r, s, c, i, j)] || null),
        masked: cls.map(c => masked(r, s, c, i, j)),
        readings: rd.map(x => ({ step: x[0], uav: x[1], cls: x[4], value: x[5] })),
      };
    }) };
  }
  function events() {
    const out = [];
    RUNS.forEach((r, ri) => {
      r.contacts.forEach((c, n) => out.push({ run: ri, step: c.step, type: "contact", kind: c.kind, index: n }));
      r.rule_events.forEach(e => out.push({ run: ri, step: e.step, type: "rule", rule: e.rule }));
    });
    return out.sort((a, b) => a.step - b.step);
  }

  // ------------------------------------------------------------------ drawing: the map
  const DPR = Math.min(2, window.devicePixelRatio || 1);
  function mapGeometry(r) {
    const [x0, x1, y0, y1] = r.airspace_km;
    const size = RUNS.length > 1 ? 520 : 600;
    const s = size / Math.max(x1 - x0, y1 - y0);
    return { x0, x1, y0, y1, s, w: Math.round((x1 - x0) * s), h: Math.round((y1 - y0) * s) };
  }
  const hatch = (() => {
    const c = document.createElement("canvas");
    c.width = c.height = 8;
    const g = c.getContext("2d");
    g.strokeStyle = "rgba(255,255,255,0.55)";
    g.lineWidth = 1;
    g.beginPath(); g.moveTo(0, 8); g.lineTo(8, 0); g.stroke();
    return c;
  })();
  function colourOf(p) {
    if (!(p > 0)) return LUT[0];
    const u = (Math.log10(p) - LOG_LO) / (LOG_HI - LOG_LO);
    return LUT[Math.max(0, Math.min(255, Math.round(u * 255)))];
  }
  function drawMap(r) {
    const g = r.ctx, geo = r.geo, k = Math.min(view.step, r.steps), L = Math.min(view.layer, r.n_classes - 1);
    const X = x => (x - geo.x0) * geo.s, Y = y => (geo.y1 - y) * geo.s;
    const cell = r.cell_km, cpx = cell * geo.s;
    g.setTransform(DPR, 0, 0, DPR, 0, 0);
    g.fillStyle = "#23272e";
    g.fillRect(0, 0, geo.w, geo.h);
    // TPM layer
    const img = r.offctx.createImageData(r.nx, r.ny);
    for (let i = 0; i < r.nx; i++) {
      for (let j = 0; j < r.ny; j++) {
        const c = colourOf(P(r, k, L, i, j)), o = ((r.ny - 1 - j) * r.nx + i) * 4;
        img.data[o] = c[0]; img.data[o + 1] = c[1]; img.data[o + 2] = c[2]; img.data[o + 3] = 255;
      }
    }
    r.offctx.putImageData(img, 0, 0);
    g.imageSmoothingEnabled = false;
    g.drawImage(r.off, X(0), Y(r.ny * cell), r.nx * cpx, r.ny * cpx);
    // rule regions
    if (view.overlays.regions && r.R) {
      const code = (i, j) => (i < 0 || j < 0 || i >= r.nx || j >= r.ny ? 0 : regionCode(r, k, L, i, j));
      g.lineWidth = 1.5;
      for (let i = 0; i < r.nx; i++) for (let j = 0; j < r.ny; j++) {
        const c = code(i, j);
        if (!c) continue;
        const x = X(i * cell), y = Y((j + 1) * cell);
        g.fillStyle = REGION_COLOURS[c]; g.fillRect(x, y, cpx, cpx);
        g.strokeStyle = REGION_EDGES[c];       // the region's outline: edges to a cell of another code
        g.beginPath();
        if (code(i - 1, j) !== c) { g.moveTo(x, y); g.lineTo(x, y + cpx); }
        if (code(i + 1, j) !== c) { g.moveTo(x + cpx, y); g.lineTo(x + cpx, y + cpx); }
        if (code(i, j + 1) !== c) { g.moveTo(x, y); g.lineTo(x + cpx, y); }
        if (code(i, j - 1) !== c) { g.moveTo(x, y + cpx); g.lineTo(x + cpx, y + cpx); }
        g.stroke();
      }
    }
    // search mask
    if (view.overlays.mask) {
      g.fillStyle = g.createPattern(hatch, "repeat");
      for (const c of r.contacts) {
        if (c.step > k || c.cls !== L) continue;
        const i0 = Math.max(0, c.cell[0] - 1), i1 = Math.min(r.nx - 1, c.cell[0] + 1);
        const j0 = Math.max(0, c.cell[1] - 1), j1 = Math.min(r.ny - 1, c.cell[1] + 1);
        g.fillRect(X(i0 * cell), Y((j1 + 1) * cell), (i1 - i0 + 1) * cpx, (j1 - j0 + 1) * cpx);
      }
    }
    // area border
    g.strokeStyle = "rgba(255,255,255,0.6)"; g.lineWidth = 1;
    g.strokeRect(X(0), Y(r.area_km[1]), r.area_km[0] * geo.s, r.area_km[1] * geo.s);
    // intelligence reports
    if (view.overlays.reports) {
      g.strokeStyle = "rgba(255,255,255,0.9)"; g.lineWidth = 1.5;
      for (const [x, y] of r.reports_km) {
        g.beginPath(); g.moveTo(X(x) - 6, Y(y)); g.lineTo(X(x) + 6, Y(y));
        g.moveTo(X(x), Y(y) - 6); g.lineTo(X(x), Y(y) + 6); g.stroke();
      }
    }
    // threat disks: declared contacts of the threat classes
    if (view.overlays.threats && r.threats.enabled) {
      g.strokeStyle = "#ff4d4d"; g.fillStyle = "rgba(255,77,77,0.12)"; g.lineWidth = 1.5;
      for (const c of r.contacts) {
        if (c.step > k || !r.threats.classes.includes(c.cls)) continue;
        g.beginPath();
        g.arc(X((c.cell[0] + 0.5) * cell), Y((c.cell[1] + 0.5) * cell), r.threats.radius_km * geo.s, 0, 2 * Math.PI);
        g.fill(); g.stroke();
      }
    }
    // true targets
    if (view.overlays.truth && r.target_xy) {
      for (let n = 0; n < r.target_xy[0].length; n++) {
        g.strokeStyle = "rgba(255,255,255,0.55)"; g.lineWidth = 1;
        g.beginPath();
        for (let t = 0; t <= k; t++) { const [x, y] = r.target_xy[t][n]; t ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)); }
        g.stroke();
        const [x, y] = r.target_xy[k][n], sub = r.target_class && r.target_class[n] === 1;
        g.fillStyle = sub ? "#ffffff" : "#ffe14d"; g.strokeStyle = "#000"; g.lineWidth = 1.2;
        g.beginPath();
        const d = sub ? -1 : 1;
        g.moveTo(X(x), Y(y) - 7 * d); g.lineTo(X(x) - 6, Y(y) + 5 * d); g.lineTo(X(x) + 6, Y(y) + 5 * d);
        g.closePath(); g.fill(); g.stroke();
      }
    }
    // contacts
    if (view.overlays.contacts) {
      for (const c of r.contacts) {
        if (c.step > k) continue;
        g.globalAlpha = c.cls === L ? 1 : 0.35;
        g.strokeStyle = KIND_COLOURS[c.kind]; g.lineWidth = 2;
        g.strokeRect(X(c.cell[0] * cell) - 2, Y((c.cell[1] + 1) * cell) - 2, cpx + 4, cpx + 4);
        g.globalAlpha = 1;
      }
    }
    // UAV tracks, planned paths, headings
    const xy = r.uav_xy;
    for (let n = 0; n < r.n_uavs; n++) {
      const col = UAV_COLOURS[n % UAV_COLOURS.length];
      if (view.overlays.tracks) {
        g.strokeStyle = col; g.lineWidth = 1.6; g.globalAlpha = 0.85;
        g.beginPath();
        for (let t = 0; t <= k; t++) { const [x, y] = xy[t][n]; t ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)); }
        g.stroke(); g.globalAlpha = 1;
      }
      if (view.overlays.plans && r.planned_paths && k < r.steps && r.uav_alive[k][n]) {
        const path = r.planned_paths[k][n];
        g.strokeStyle = "#ffffff"; g.lineWidth = 1.4; g.setLineDash([4, 3]);
        g.beginPath();
        path.forEach(([x, y], h) => (h ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y))));
        g.stroke(); g.setLineDash([]);
        g.fillStyle = col;
        for (let h = 1; h < path.length; h++) { g.beginPath(); g.arc(X(path[h][0]), Y(path[h][1]), 2.2, 0, 2 * Math.PI); g.fill(); }
      }
      const [x, y] = xy[k][n], hd = r.uav_heading[k][n];
      const px = X(x), py = Y(y), ca = Math.cos(hd), sa = -Math.sin(hd);
      if (!r.uav_alive[k][n]) {
        g.strokeStyle = "#bbb"; g.lineWidth = 2;
        g.beginPath(); g.moveTo(px - 5, py - 5); g.lineTo(px + 5, py + 5); g.moveTo(px + 5, py - 5); g.lineTo(px - 5, py + 5); g.stroke();
        continue;
      }
      g.fillStyle = col; g.strokeStyle = "#fff"; g.lineWidth = 1.3;
      g.beginPath();
      g.moveTo(px + 10 * ca, py + 10 * sa);
      g.lineTo(px - 6 * ca - 5 * sa, py - 6 * sa + 5 * ca);
      g.lineTo(px - 3 * ca, py - 3 * sa);
      g.lineTo(px - 6 * ca + 5 * sa, py - 6 * sa - 5 * ca);
      g.closePath(); g.fill(); g.stroke();
    }
    // hovered cell
    if (view.hover) {
      const [i, j] = view.hover;
      g.strokeStyle = "#fff"; g.lineWidth = 1.5;
      g.strokeRect(X(i * cell), Y((j + 1) * cell), cpx, cpx);
    }
    g.fillStyle = "rgba(0,0,0,0.55)"; g.fillRect(4, 4, 150, 18);
    g.fillStyle = "#fff"; g.font = "12px system-ui, sans-serif";
    g.fillText(`${CLASSES[L]} layer · step ${k}${view.step > r.steps ? " (end)" : ""}`, 9, 17);
  }

  // ------------------------------------------------------------------ drawing: the panel
  const fmtP = p => (p === null || p === undefined) ? "—" : (p <= 0 ? "< 1e-9" : (p >= 0.01 ? p.toFixed(4) : p.toExponential(3)));
  const fmtTime = s => { const m = Math.floor(s / 60), ss = Math.round(s - 60 * m); return `${m}:${String(ss).padStart(2, "0")}`; };
  const esc = s => String(s).replace(/[&<>"]/g, ch => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[ch]));
  function drawPanel(r) {
    const s = runState(r, view.step), k = s.step;
    const prev = k > 0 ? runState(r, k - 1) : null;
    const delta = (a, b) => (prev && a !== null && b !== null && a > b ? ` <b>+${a - b}</b>` : "");
    const ruleSince = (() => {
      const rb = r.rule_by_step; if (!rb || rb[k] < 0) return "";
      let t = k; while (t > 0 && rb[t - 1] === rb[k]) t--;
      return ` (since step ${t})`;
    })();
    const rows = [
      ["step", `${k} / ${r.steps}${s.ended ? " — episode over" : ""} · t = ${fmtTime(s.time_s)} (${(r.dt_s).toFixed(0)} s/step)`],
      ["declared", `${s.declared ?? "—"} / ${r.n_targets}${delta(s.declared, prev && prev.declared)}`],
      ["first detected", `${s.detected ?? "—"} / ${r.n_targets}${delta(s.detected, prev && prev.detected)}`],
      ["false contacts", `${s.false_contacts}${delta(s.false_contacts, prev && prev.false_contacts)} · duplicates ${s.duplicates}`],
      ["active rule", s.active_rule ? esc(s.active_rule) + ruleSince : "none"],
      ["plan (step k)", s.plan_ms === null ? "—" : `${s.plan_ms.toFixed(2)} ms · ${s.evaluations ?? "—"} evaluations` +
        (s.utility !== null && s.utility !== undefined ? ` · utility ${s.utility.toFixed(3)}` : "")],
    ];
    let html = "<table>" + rows.map(([a, b]) => `<tr><td>${a}</td><td>${b}</td></tr>`).join("") + "</table>";
    html += '<table class="uavs"><tr><td>UAV</td><td>x, y km</td><td title="compass: clockwise from north">course</td><td>next turn</td><td></td></tr>';
    for (let n = 0; n < r.n_uavs; n++) {
      const [x, y] = r.uav_xy[k][n];
      const hd = ((90 - r.uav_heading[k][n] * 180 / Math.PI) % 360 + 360) % 360;  // compass, clockwise from north
      const turn = r.turn_deg && k < r.steps && r.uav_alive[k][n] ? r.turn_deg[k][n] : null;
      const tt = turn === null ? "—" : (turn === 0 ? "straight" : (turn > 0 ? `left ${turn.toFixed(0)}°` : `right ${(-turn).toFixed(0)}°`));
      html += `<tr><td><span class="dot" style="background:${UAV_COLOURS[n % UAV_COLOURS.length]}"></span> ${n + 1}</td>` +
        `<td>${x.toFixed(2)}, ${y.toFixed(2)}</td><td>${hd.toFixed(0)}°</td><td>${tt}</td>` +
        `<td>${r.uav_alive[k][n] ? "" : "lost"}</td></tr>`;
    }
    html += "</table>";
    const ev = [];
    r.contacts.forEach((c, n) => {
      if (c.step === k) ev.push(`<b>contact ${n + 1}</b>: ${CLASSES[c.cls]} (${c.cell[0]}, ${c.cell[1]}), ` +
        `<span style="color:${KIND_COLOURS[c.kind]}">${c.kind}</span>${c.target >= 0 ? ", target " + (c.target + 1) : ""}`);
    });
    r.rule_events.forEach(e => { if (e.step === k) ev.push(`<b>rule</b> ${esc(e.rule)} applied`); });
    (r.first_detected_step || []).forEach((t, n) => { if (t === k) ev.push(`<b>target ${n + 1}</b> first detected`); });
    html += `<div class="events">${ev.length ? ev.join("<br>") : "no event at this step"}</div>`;
    r.panel.innerHTML = html;
  }

  // ------------------------------------------------------------------ drawing: the chart
  const chart = { el: $("chart"), pad: { l: 32, r: 18, t: 8, b: 24 } };
  function drawChart() {
    const c = chart.el, g = c.getContext("2d"), W = chart.w, H = chart.h, p = chart.pad;
    g.setTransform(DPR, 0, 0, DPR, 0, 0);
    g.clearRect(0, 0, W, H);
    const ymax = Math.max(1, ...RUNS.map(r => r.n_targets));
    const X = t => p.l + (W - p.l - p.r) * (STEPS ? t / STEPS : 0), Y = v => H - p.b - (H - p.t - p.b) * v / ymax;
    g.strokeStyle = "#343b45"; g.fillStyle = "#9aa3ad"; g.font = "11px system-ui, sans-serif"; g.lineWidth = 1;
    for (let v = 0; v <= ymax; v++) {
      g.beginPath(); g.moveTo(p.l, Y(v)); g.lineTo(W - p.r, Y(v)); g.stroke();
      g.fillText(String(v), p.l - 14, Y(v) + 4);
    }
    const tickStep = STEPS > 100 ? 20 : (STEPS > 40 ? 10 : 5);
    for (let t = 0; t <= STEPS; t += tickStep) g.fillText(String(t), X(t) - 6, H - 8);
    RUNS.forEach((r, ri) => {
      g.strokeStyle = RUN_COLOURS[ri];
      for (const [series, dash] of [[r.found_by_step, []], [r.detected_by_step, [5, 4]]]) {
        if (!series) continue;
        g.setLineDash(dash); g.lineWidth = 2;
        g.beginPath();
        series.forEach((v, t) => {
          if (t === 0) { g.moveTo(X(0), Y(v)); return; }
          g.lineTo(X(t), Y(series[t - 1])); g.lineTo(X(t), Y(v));   // steps, not slopes
        });
        g.stroke();
      }
      g.setLineDash([]);
    });
    g.strokeStyle = "#ffffff"; g.lineWidth = 1.5;
    g.beginPath(); g.moveTo(X(view.step), p.t); g.lineTo(X(view.step), H - p.b); g.stroke();
    if (RUNS.length > 1) {
      RUNS.forEach((r, ri) => { g.fillStyle = RUN_COLOURS[ri]; g.fillText(r.label, p.l + 8, p.t + 12 + 14 * ri); });
    }
  }
  function setupChart() {
    const W = RUNS.length > 1 ? 720 : 640, H = 190;
    chart.w = W; chart.h = H;
    chart.el.width = W * DPR; chart.el.height = H * DPR;
    chart.el.style.width = W + "px"; chart.el.style.height = H + "px";
    const pick = ev => {
      const rect = chart.el.getBoundingClientRect(), p = chart.pad;
      const u = (ev.clientX - rect.left - p.l) / (W - p.l - p.r);
      setStep(Math.round(u * STEPS));
    };
    let drag = false;
    chart.el.addEventListener("mousedown", ev => { drag = true; pick(ev); });
    window.addEventListener("mouseup", () => { drag = false; });
    chart.el.addEventListener("mousemove", ev => { if (drag) pick(ev); });
  }
  function drawColourbar() {
    const c = $("colourbar"), W = 300, H = 34;
    c.width = W * DPR; c.height = H * DPR; c.style.width = W + "px"; c.style.height = H + "px";
    const g = c.getContext("2d");
    g.setTransform(DPR, 0, 0, DPR, 0, 0);
    for (let x = 0; x < W - 20; x++) {
      const col = LUT[Math.round(x / (W - 21) * 255)];
      g.fillStyle = `rgb(${col[0]},${col[1]},${col[2]})`; g.fillRect(10 + x, 2, 1, 12);
    }
    g.fillStyle = "#9aa3ad"; g.font = "11px system-ui, sans-serif";
    for (let d = Math.ceil(LOG_LO); d <= LOG_HI; d++) {
      const x = 10 + (d - LOG_LO) / (LOG_HI - LOG_LO) * (W - 21);
      g.fillRect(x, 14, 1, 4);
      g.fillText(d === 0 ? "1" : `1e${d}`, x - 9, 30);
    }
  }

  // ------------------------------------------------------------------ hover
  const tip = $("tip");
  function showTip(ev) {
    if (!view.hover) { tip.style.display = "none"; return; }
    const [i, j] = view.hover, info = cellInfo(i, j), r0 = RUNS[0];
    let html = `<div class="h">cell (${i}, ${j}) · centre (${((i + 0.5) * r0.cell_km).toFixed(2)}, ${((j + 0.5) * r0.cell_km).toFixed(2)}) km · step ${view.step}</div>`;
    info.runs.forEach((ri, n) => {
      if (!ri) return;
      const r = RUNS[n], s = Math.min(view.step, r.steps);
      if (RUNS.length > 1) html += `<div style="color:${RUN_COLOURS[n]};margin-top:3px">${esc(r.label)}</div>`;
      for (let c = 0; c < r.n_classes; c++) {
        const tags = [ri.region[c], ri.masked[c] ? "masked" : null].filter(Boolean).join(", ");
        html += `<div>${CLASSES[c]}: p = <b>${fmtP(ri.p[c])}</b>` +
          (ri.predicted[c] !== null ? ` <span class="h">(predicted ${fmtP(ri.predicted[c])})</span>` : "") +
          (tags ? ` · ${tags}` : "") + "</div>";
        const rd = ri.readings.filter(x => x.cls === c);
        if (rd.length) {
          const det = rd.filter(x => x.value === 1).length;
          const last = rd.slice(-8).map(x => `<span class="${x.value ? "det" : "neg"} ${x.step === s ? "now" : ""}">` +
            `${x.step}:U${x.uav + 1}${x.value ? "+" : "−"}</span>`).join(" ");
          html += `<div class="h">&nbsp; ${rd.length} reading${rd.length > 1 ? "s" : ""}, ${det} detection${det === 1 ? "" : "s"}` +
            `${rd.length > 8 ? "; last 8" : ""}: ${last}</div>`;
        } else {
          html += `<div class="h">&nbsp; no reading yet</div>`;
        }
      }
    });
    tip.innerHTML = html;
    tip.style.display = "block";
    const w = tip.offsetWidth, h = tip.offsetHeight;
    let x = ev.clientX + 16, y = ev.clientY + 16;
    if (x + w > window.innerWidth - 4) x = ev.clientX - w - 12;
    if (y + h > window.innerHeight - 4) y = ev.clientY - h - 12;
    tip.style.left = Math.max(2, x) + "px"; tip.style.top = Math.max(2, y) + "px";
  }

  // ------------------------------------------------------------------ controls
  function render() {
    for (const r of RUNS) { drawMap(r); drawPanel(r); }
    drawChart();
    $("slider").value = String(view.step);
    $("stepbox").textContent = `step ${view.step} / ${STEPS}`;
    $("b-play").innerHTML = view.playing ? "&#x275A;&#x275A; pause" : "&#x25B6; play";
  }
  function setStep(k) {
    k = Math.max(0, Math.min(STEPS, Math.round(Number(k)) || 0));
    view.step = k;
    render();
    return k;
  }
  let last = 0, acc = 0;
  function tick(ts) {
    if (!view.playing) return;
    acc += (ts - last) / 1000 * view.speed; last = ts;
    if (acc >= 1) {
      const n = Math.floor(acc); acc -= n;
      if (view.step >= STEPS) { pause(); return; }
      setStep(view.step + n);
      if (view.step >= STEPS) { pause(); return; }
    }
    requestAnimationFrame(tick);
  }
  function play() {
    if (view.playing) return;
    if (view.step >= STEPS) view.step = 0;
    view.playing = true; acc = 1; last = performance.now();
    requestAnimationFrame(tick);
    render();
  }
  function pause() { view.playing = false; render(); }
  function setLayer(l) {
    const i = typeof l === "string" ? CLASSES.indexOf(l) : Number(l);
    if (!(i >= 0 && i < NCLS)) throw new Error(`layer: expected 0..${NCLS - 1} or a class name, got ${l}`);
    view.layer = i;
    document.querySelectorAll('input[name="layer"]').forEach(x => { x.checked = Number(x.value) === i; });
    render();
  }
  function setOverlay(name, on) {
    if (!(name in view.overlays)) throw new Error(`overlay: unknown ${name}`);
    view.overlays[name] = !!on;
    $("o-" + name).checked = !!on;
    render();
  }
  const eventSteps = () => [...new Set(RUNS.flatMap(r => [...r.eventSteps]))].sort((a, b) => a - b);
  function jumpEvent(dir) {
    const ev = eventSteps();
    const t = dir > 0 ? ev.find(s => s > view.step) : ev.reverse().find(s => s < view.step);
    if (t !== undefined) setStep(t);
  }
  function setupControls() {
    const sl = $("slider");
    sl.max = String(STEPS);
    sl.addEventListener("input", () => { pause(); setStep(sl.value); });
    $("b-first").onclick = () => setStep(0);
    $("b-prev").onclick = () => setStep(view.step - 1);
    $("b-next").onclick = () => setStep(view.step + 1);
    $("b-last").onclick = () => setStep(STEPS);
    $("b-play").onclick = () => (view.playing ? pause() : play());
    $("b-pev").onclick = () => jumpEvent(-1);
    $("b-nev").onclick = () => jumpEvent(1);
    $("speed").onchange = ev => { view.speed = Number(ev.target.value); };
    const lay = $("layers");
    CLASSES.forEach((c, i) => {
      const lab = document.createElement("label");
      lab.innerHTML = `<input type="radio" name="layer" value="${i}" ${i === 0 ? "checked" : ""}> ${c}`;
      lab.querySelector("input").onchange = () => setLayer(i);
      lay.appendChild(lab);
    });
    for (const name of Object.keys(view.overlays)) {
      $("o-" + name).onchange = ev => setOverlay(name, ev.target.checked);
    }
    const ticks = $("ticks");
    RUNS.forEach(r => {
      const marks = r.contacts.map(c => [c.step, KIND_COLOURS[c.kind]]).concat(r.rule_events.map(e => [e.step, "#c77dff"]));
      for (const [s, col] of marks) {
        const m = document.createElement("span");
        m.style.left = (STEPS ? 100 * s / STEPS : 0) + "%"; m.style.background = col;
        m.title = `step ${s}`;
        ticks.appendChild(m);
      }
    });
    document.addEventListener("keydown", ev => {
      if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
      const big = ev.shiftKey ? 10 : 1;
      const keys = {
        ArrowLeft: () => { pause(); setStep(view.step - big); },
        ArrowRight: () => { pause(); setStep(view.step + big); },
        PageUp: () => { pause(); setStep(view.step - 10); },
        PageDown: () => { pause(); setStep(view.step + 10); },
        Home: () => { pause(); setStep(0); },
        End: () => { pause(); setStep(STEPS); },
        " ": () => (view.playing ? pause() : play()),
        "[": () => { pause(); jumpEvent(-1); },
        "]": () => { pause(); jumpEvent(1); },
        l: () => setLayer((view.layer + 1) % NCLS), L: () => setLayer((view.layer + 1) % NCLS),
        t: () => setOverlay("truth", !view.overlays.truth), T: () => setOverlay("truth", !view.overlays.truth),
      };
      const f = keys[ev.key];
      if (!f) return;
      if (ev.target && ev.target.tagName === "SELECT") return;
      ev.preventDefault();
      f();
    });
  }
  function setupRuns() {
    const main = $("main");
    RUNS.forEach((r, ri) => {
      const card = document.createElement("div");
      card.className = "run";
      card.innerHTML = `<h2><span class="swatch" style="background:${RUN_COLOURS[ri]}"></span>${esc(r.label)}</h2>`;
      const cv = document.createElement("canvas");
      cv.className = "map"; cv.id = `map-${ri}`;
      r.geo = mapGeometry(r);
      cv.width = r.geo.w * DPR; cv.height = r.geo.h * DPR;
      cv.style.width = r.geo.w + "px"; cv.style.height = r.geo.h + "px";
      r.canvas = cv; r.ctx = cv.getContext("2d");
      r.off = document.createElement("canvas"); r.off.width = r.nx; r.off.height = r.ny;
      r.offctx = r.off.getContext("2d");
      const panel = document.createElement("div");
      panel.className = "stats"; panel.id = `panel-${ri}`;
      r.panel = panel;
      card.appendChild(cv); card.appendChild(panel);
      main.appendChild(card);
      cv.addEventListener("mousemove", ev => {
        const rect = cv.getBoundingClientRect();
        const x = r.geo.x0 + (ev.clientX - rect.left) / r.geo.s, y = r.geo.y1 - (ev.clientY - rect.top) / r.geo.s;
        const i = Math.floor(x / r.cell_km), j = Math.floor(y / r.cell_km);
        const inside = i >= 0 && j >= 0 && i < r.nx && j < r.ny;
        const h = inside ? [i, j] : null;
        if (String(h) !== String(view.hover)) { view.hover = h; RUNS.forEach(drawMap); }
        showTip(ev);
      });
      cv.addEventListener("mouseleave", () => { view.hover = null; tip.style.display = "none"; RUNS.forEach(drawMap); });
    });
    const sub = [];
    if (DATA.world) sub.push(DATA.world.same ? `comparing two runs on ${DATA.world.note}`
                                             : `<span class="warn">warning: ${esc(DATA.world.note)}</span>`);
    const r0 = RUNS[0];
    sub.push(`${r0.nx} × ${r0.ny} cells of ${r0.cell_km} km · ${r0.n_uavs} UAVs · ${r0.n_targets} targets · ` +
             `${STEPS} steps of ${r0.dt_s.toFixed(0)} s`);
    $("subtitle").innerHTML = sub.join(" · ");
  }

  async function start() {
    if (typeof DecompressionStream === "undefined") {
      throw new Error("this browser lacks DecompressionStream (use a current Chromium, Firefox or Safari)");
    }
    for (const r of RUNS) await prepare(r);
    setupRuns(); setupControls(); setupChart(); drawColourbar();
    render();
    const api = {
      steps: STEPS, runs: RUNS.length, ready: true, readyMs: performance.now(),
      setStep, state, play, pause, setLayer, setOverlay, events,
      cell: cellInfo, get step() { return view.step; },
    };
    window.replay = api;
    window.dispatchEvent(new CustomEvent("replay-ready", { detail: api }));
  }
  start().catch(err => {
    const e = $("error");
    e.style.display = "block";
    e.textContent = "The replay could not start: " + err.message;
    console.error(err);
  });
})();
