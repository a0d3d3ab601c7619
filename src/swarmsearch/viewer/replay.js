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
 *   replay.setTail(n), replay.setMap("fleet" | u), replay.cell(i, j), replay.events(),
 *   replay.layerOrder, replay.palette
 *
 * Under own beliefs (a run with tpm_uav and links) the map can be any one UAV's or the fleet
 * view (the live UAVs' mean map), and the messages delivered at step k are drawn as lines.
 *
 * Colours: the TPM is a grey ramp (lightness only), so hue is left to the overlays.  Meanings
 * take the warm hues (rule regions orange, threats and false contacts red, duplicates yellow,
 * true contacts green, truth white); the UAVs take cool hues (blues, violets, pinks), which stay
 * apart from the warm ones for red-green colour-blind readers too, and carry their number.
 */
(function () {
  "use strict";
  const DATA = JSON.parse(document.getElementById("replay-data").textContent);
  const RUNS = DATA.runs;
  const CODE_MAX = 65535;
  // cool hues only (185-335 degrees), each at least CIELAB dE 15 from every meaning colour and,
  // for UAVs 1-4, from each other, for normal, protan and deutan vision (tests/test_viewer.py);
  // each UAV also carries its number on the map
  const UAV_COLOURS = ["#8f83fc", "#3499b2", "#d9b4fd", "#f91fa2", "#7588d7", "#c4d5ee", "#f91f8c",
                       "#75b0d7"];
  const RUN_COLOURS = ["#e6e6e6", "#8fb8ff"];
  const KIND_COLOURS = { true: "#3ddc4a", duplicate: "#ffd60a", false: "#ff3b30" };
  const THREAT_COLOUR = "#ff3b30";
  const REGION_COLOUR = "#ff9f1c";
  const REGION_FILLS = [null, "rgba(255,159,28,0.16)", "rgba(255,159,28,0.05)", "rgba(255,159,28,0.10)"];
  const REGION_DASHES = [null, [], [1.5, 2.5], [5, 3]];       // hp solid, lp dotted, mp dashed
  const REGION_NAMES = ["", "hp", "lp", "mp"];
  const RULE_TICK = REGION_COLOUR;
  const MEANING_COLOURS = { region: REGION_COLOUR, threat: THREAT_COLOUR, truth: "#ffffff",
                            report: "#ffffff", ...Object.fromEntries(Object.entries(KIND_COLOURS)
                              .map(([k, v]) => ["contact_" + k, v])) };
  const LINK_COLOUR = "#ffffff";
  const LAYER_ORDER = ["map", "regions", "mask", "reports", "tracks", "plans", "links", "uavs",
                       "threats", "contacts", "truth", "hover"];
  const LUT = DATA.colour.lut.map(h => [parseInt(h.slice(0, 2), 16), parseInt(h.slice(2, 4), 16),
                                        parseInt(h.slice(4, 6), 16)]);
  const [LOG_LO, LOG_HI] = DATA.colour.log_range;
  const STEPS = Math.max(...RUNS.map(r => r.steps));
  const NCLS = Math.max(...RUNS.map(r => r.n_classes));
  const CLASSES = RUNS[0].classes;
  const OWN = RUNS.some(r => r.tpm_uav && r.links);       // a run with a map per UAV
  const MAP_UAVS = Math.max(0, ...RUNS.filter(r => r.tpm_uav && r.links).map(r => r.n_uavs));
  const $ = id => document.getElementById(id);

  // map: -1 the fleet view (the shared map, or the live UAVs' mean map under own beliefs), else
  // the UAV whose own map is drawn (0-based; runs without per-UAV maps draw their one map)
  const view = { step: 0, layer: 0, playing: false, speed: 10, hover: null, mouse: null, tail: 25,
                 map: -1,
                 overlays: { regions: true, mask: true, threats: true, tracks: true, plans: true,
                             contacts: true, reports: true, links: true, truth: false } };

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
  async function decodeBits(enc) {        // packbits order: most significant bit first
    const raw = await inflate(enc.data), n = enc.shape.reduce((a, b) => a * b, 1);
    const out = new Uint8Array(n);
    for (let i = 0; i < n; i++) out[i] = (raw[i >> 3] >> (7 - (i & 7))) & 1;
    return out;
  }
  async function prepare(r) {
    r.P = await decodeFrames(r.tpm);
    r.own = !!(r.tpm_uav && r.links);
    r.Puav = r.own ? await decodeFrames(r.tpm_uav) : null;   // [T+1, N, C, nx, ny]
    r.L = r.own ? await decodeBits(r.links) : null;           // [T, N, N]: u's message reached v
    r.mean = null;                                            // the fleet view's frame, cached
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
  // the UAV whose map a run shows (-1: its fleet view or its one shared map)
  const shownUav = r => (r.own && view.map >= 0 && view.map < r.n_uavs ? view.map : -1);
  function fleetMean(r, t) {           // the mean of the live UAVs' maps at step t (all if none is)
    if (r.mean && r.mean.t === t) return r.mean.arr;
    const n = r.n_uavs, size = r.n_classes * r.per;
    let live = [...Array(n).keys()].filter(u => r.uav_alive[t][u]);
    if (!live.length) live = [...Array(n).keys()];
    const arr = new Float64Array(size);
    for (const u of live) {
      const o = (t * n + u) * size;
      for (let x = 0; x < size; x++) arr[x] += r.Puav[o + x];
    }
    for (let x = 0; x < size; x++) arr[x] /= live.length;
    r.mean = { t, arr };
    return arr;
  }
  function frameOf(r, t) {             // [array, offset] of the map a run shows at step t
    const size = r.n_classes * r.per;
    if (!r.own) return [r.P, t * size];
    const u = shownUav(r);
    return u >= 0 ? [r.Puav, (t * r.n_uavs + u) * size] : [fleetMean(r, t), 0];
  }
  const V = (r, t, c, i, j) => { const [a, o] = frameOf(r, t); return a[o + (c * r.nx + i) * r.ny + j]; };
  const Puav = (r, t, u, c, i, j) => r.Puav[(((t * r.n_uavs + u) * r.n_classes + c) * r.nx + i) * r.ny + j];
  // the rule regions and the predicted map of the trace are UAV 0's under own beliefs
  const regionsShown = r => !r.own || shownUav(r) === 0;
  function linksAt(r, s) {             // the messages delivered at step s, as [sender, receiver]
    const out = [];
    if (!r.L || s < 1 || s > r.steps) return out;
    const n = r.n_uavs, base = (s - 1) * n * n;
    for (let u = 0; u < n; u++) for (let v = 0; v < n; v++) if (r.L[base + u * n + v]) out.push([u, v]);
    return out;
  }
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
  function rulesAt(r, s) {             // the rules applied at step s, in order
    return r.rule_events.filter(e => e.step === s).map(e => e.rule);
  }
  function lastRuleStep(r, s) {        // the latest step <= s at which rules were applied (-1 none)
    let t = -1;
    for (const e of r.rule_events) if (e.step <= s && e.step > t) t = e.step;
    return t;
  }
  function runState(r, k) {
    const s = Math.min(k, r.steps);
    const rule = at(r.rule_by_step, s);
    const total = s < r.steps ? at(r.plan_ms, s) : null;
    const comp = s < r.steps && r.compile_ms ? at(r.compile_ms, s) : null;
    const since = lastRuleStep(r, s);
    const active = rule !== null && rule >= 0 ? (r.rules[rule] || `rule ${rule}`) : null;
    return {
      step: s, ended: k > r.steps, time_s: s * r.dt_s,
      declared: at(r.found_by_step, s), detected: at(r.detected_by_step, s),
      false_contacts: at(r.false_by_step, s), duplicates: at(r.duplicate_by_step, s),
      contacts: r.contacts.filter(c => c.step <= s).length, n_targets: r.n_targets,
      active_rule: active,
      active_rules: active === null ? [] : (since >= 0 ? rulesAt(r, since) : [active]),
      rule_since: active === null ? null : (since >= 0 ? since : null),
      rules_applied: rulesAt(r, s),
      // planning time of the decision at step k, without the time spent compiling kernels
      plan_ms: total === null ? null : (comp ? Math.max(0, total - comp) : total),
      compile_ms: comp,
      evaluations: s < r.steps ? at(r.evaluations, s) : null,
      utility: s < r.steps ? at(r.utility, s) : null,
      uavs_alive: r.uav_alive[s].reduce((a, b) => a + b, 0),
      planner: r.planner, scenario: r.scenario, seed: r.seed,
      belief: r.own ? "own" : "shared",
      shown_map: r.own ? (shownUav(r) >= 0 ? shownUav(r) : "fleet") : "shared",
      links: r.own ? linksAt(r, s) : null,
    };
  }
  function state() {
    const s = runState(RUNS[0], view.step);
    return Object.assign(s, {
      step: view.step, steps: STEPS, layer: CLASSES[view.layer], playing: view.playing,
      tail: view.tail, overlays: Object.assign({}, view.overlays),
      map: view.map < 0 ? "fleet" : view.map,
      runs: RUNS.map(r => runState(r, view.step)),
    });
  }
  function cellInfo(i, j) {
    return { i, j, runs: RUNS.map(r => {
      if (i < 0 || j < 0 || i >= r.nx || j >= r.ny) return null;
      const s = Math.min(view.step, r.steps);
      const cls = [...Array(r.n_classes).keys()];
      const rd = (r.byCell.get(i * r.ny + j) || []).filter(x => x[0] <= s);
      const reg = regionsShown(r);
      return {
        p: cls.map(c => V(r, s, c, i, j)),          // of the map shown
        p_uav: r.own ? [...Array(r.n_uavs).keys()].map(u => cls.map(c => Puav(r, s, u, c, i, j))) : null,
        predicted: cls.map(c => (reg ? Ppred(r, s, c, i, j) : null)),
        region: cls.map(c => (reg ? REGION_NAMES[regionCode(r, s, c, i, j)] || null : null)),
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
  const hatch = (() => {
    const c = document.createElement("canvas");
    c.width = c.height = 6;
    const g = c.getContext("2d");
    g.strokeStyle = "rgba(255,255,255,0.5)";
    g.lineWidth = 1;
    g.beginPath(); g.moveTo(0, 6); g.lineTo(6, 0); g.stroke();
    return c;
  })();
  function colourOf(p) {
    if (!(p > 0)) return LUT[0];
    const u = (Math.log10(p) - LOG_LO) / (LOG_HI - LOG_LO);
    return LUT[Math.max(0, Math.min(255, Math.round(u * 255)))];
  }
  const uavColour = n => UAV_COLOURS[n % UAV_COLOURS.length];
  // the alpha of a track segment `age` steps old: 1 now, fading to 0.15 at the end of the tail
  function tailAlpha(age, len) { return 0.15 + 0.85 * Math.max(0, 1 - age / Math.max(1, len)); }
  function tailStart(k) { return view.tail < 0 ? 0 : Math.max(0, k - view.tail); }
  function strokeTail(g, pts, k, width) {   // pts(t) -> [x, y] px; segments t-1..t for t in the tail
    const t0 = tailStart(k), len = view.tail < 0 ? Math.max(25, k) : view.tail;
    g.lineWidth = width; g.lineCap = "round";
    for (let t = Math.max(1, t0 + 1); t <= k; t++) {
      const [ax, ay] = pts(t - 1), [bx, by] = pts(t);
      g.globalAlpha = tailAlpha(k - t, len);
      g.beginPath(); g.moveTo(ax, ay); g.lineTo(bx, by); g.stroke();
    }
    g.globalAlpha = 1; g.lineCap = "butt";
  }
  const LAYERS = {
    map(r, g, c) {
      const img = r.offctx.createImageData(r.nx, r.ny);
      const [arr, off] = frameOf(r, c.k), base = off + c.L * r.per;
      for (let i = 0; i < r.nx; i++) {
        for (let j = 0; j < r.ny; j++) {
          const col = colourOf(arr[base + i * r.ny + j]), o = ((r.ny - 1 - j) * r.nx + i) * 4;
          img.data[o] = col[0]; img.data[o + 1] = col[1]; img.data[o + 2] = col[2]; img.data[o + 3] = 255;
        }
      }
      r.offctx.putImageData(img, 0, 0);
      g.imageSmoothingEnabled = false;
      g.drawImage(r.off, c.X(0), c.Y(r.ny * c.cell), r.nx * c.cpx, r.ny * c.cpx);
      g.strokeStyle = "rgba(255,255,255,0.5)"; g.lineWidth = 1;     // the search area's border
      g.strokeRect(c.X(0), c.Y(r.area_km[1]), r.area_km[0] * r.geo.s, r.area_km[1] * r.geo.s);
    },
    regions(r, g, c) {                 // a light fill and an outline per level: hp solid, mp dashed, lp dotted
      if (!view.overlays.regions || !r.R || !regionsShown(r)) return;
      const code = (i, j) => (i < 0 || j < 0 || i >= r.nx || j >= r.ny ? 0 : regionCode(r, c.k, c.L, i, j));
      for (let i = 0; i < r.nx; i++) for (let j = 0; j < r.ny; j++) {
        const v = code(i, j);
        if (v) { g.fillStyle = REGION_FILLS[v]; g.fillRect(c.X(i * c.cell), c.Y((j + 1) * c.cell), c.cpx, c.cpx); }
      }
      g.strokeStyle = REGION_COLOUR; g.lineWidth = 1.6;
      for (const v of [2, 3, 1]) {
        g.setLineDash(REGION_DASHES[v]);
        g.beginPath();
        for (let i = 0; i < r.nx; i++) for (let j = 0; j < r.ny; j++) {
          if (code(i, j) !== v) continue;
          const x = c.X(i * c.cell), y = c.Y((j + 1) * c.cell), d = c.cpx;
          if (code(i - 1, j) !== v) { g.moveTo(x, y); g.lineTo(x, y + d); }
          if (code(i + 1, j) !== v) { g.moveTo(x + d, y); g.lineTo(x + d, y + d); }
          if (code(i, j + 1) !== v) { g.moveTo(x, y); g.lineTo(x + d, y); }
          if (code(i, j - 1) !== v) { g.moveTo(x, y + d); g.lineTo(x + d, y + d); }
        }
        g.stroke();
      }
      g.setLineDash([]);
    },
    mask(r, g, c) {
      if (!view.overlays.mask) return;
      g.fillStyle = g.createPattern(hatch, "repeat");
      for (const ct of r.contacts) {
        if (ct.step > c.k || ct.cls !== c.L) continue;
        const i0 = Math.max(0, ct.cell[0] - 1), i1 = Math.min(r.nx - 1, ct.cell[0] + 1);
        const j0 = Math.max(0, ct.cell[1] - 1), j1 = Math.min(r.ny - 1, ct.cell[1] + 1);
        g.fillRect(c.X(i0 * c.cell), c.Y((j1 + 1) * c.cell), (i1 - i0 + 1) * c.cpx, (j1 - j0 + 1) * c.cpx);
      }
    },
    reports(r, g, c) {
      if (!view.overlays.reports) return;
      g.strokeStyle = "rgba(255,255,255,0.85)"; g.lineWidth = 1.5;
      for (const [x, y] of r.reports_km) {
        const px = c.X(x), py = c.Y(y);
        g.beginPath(); g.moveTo(px - 5, py); g.lineTo(px + 5, py); g.moveTo(px, py - 5); g.lineTo(px, py + 5); g.stroke();
      }
    },
    tracks(r, g, c) {
      if (!view.overlays.tracks || view.tail === 0) return;
      for (let n = 0; n < r.n_uavs; n++) {
        g.strokeStyle = uavColour(n);
        strokeTail(g, t => { const [x, y] = r.uav_xy[t][n]; return [c.X(x), c.Y(y)]; }, c.k, 2);
      }
    },
    plans(r, g, c) {
      if (!view.overlays.plans || !r.planned_paths || c.k >= r.steps) return;
      for (let n = 0; n < r.n_uavs; n++) {
        if (!r.uav_alive[c.k][n]) continue;
        const path = r.planned_paths[c.k][n], col = uavColour(n);
        g.strokeStyle = "rgba(0,0,0,0.6)"; g.lineWidth = 3; g.setLineDash([4, 3]);   // a dark casing
        g.beginPath();
        path.forEach(([x, y], h) => (h ? g.lineTo(c.X(x), c.Y(y)) : g.moveTo(c.X(x), c.Y(y))));
        g.stroke();
        g.strokeStyle = col; g.lineWidth = 1.5;
        g.stroke(); g.setLineDash([]);
        g.fillStyle = col;
        for (let h = 1; h < path.length; h++) {
          g.beginPath(); g.arc(c.X(path[h][0]), c.Y(path[h][1]), 2.2, 0, 2 * Math.PI); g.fill();
        }
      }
    },
    links(r, g, c) {                   // the messages delivered at step k: solid both ways, dashed one way
      if (!view.overlays.links || !r.L) return;
      const n = r.n_uavs, pairs = linksAt(r, c.k);
      if (!pairs.length) return;
      const on = new Set(pairs.map(([u, v]) => u * n + v));
      g.lineCap = "round";
      for (let u = 0; u < n; u++) {
        for (let v = u + 1; v < n; v++) {
          const uv = on.has(u * n + v), vu = on.has(v * n + u);
          if (!uv && !vu) continue;
          let [ax, ay] = r.uav_xy[c.k][u], [bx, by] = r.uav_xy[c.k][v];
          if (!uv) [ax, ay, bx, by] = [bx, by, ax, ay];        // one way: a -> b
          ax = c.X(ax); ay = c.Y(ay); bx = c.X(bx); by = c.Y(by);
          const len = Math.hypot(bx - ax, by - ay);
          g.setLineDash(uv && vu ? [] : [5, 4]);
          g.strokeStyle = "rgba(0,0,0,0.6)"; g.lineWidth = 4;   // a dark casing on any grey
          g.beginPath(); g.moveTo(ax, ay); g.lineTo(bx, by); g.stroke();
          g.strokeStyle = LINK_COLOUR; g.lineWidth = 1.6;
          g.beginPath(); g.moveTo(ax, ay); g.lineTo(bx, by); g.stroke();
          g.setLineDash([]);
          if (!(uv && vu) && len > 24) {     // an arrowhead past the middle, towards the receiver
            const ux = (bx - ax) / len, uy = (by - ay) / len;
            const tx = ax + (0.5 * len + 5) * ux, ty = ay + (0.5 * len + 5) * uy;   // clear of the markers
            g.fillStyle = LINK_COLOUR; g.strokeStyle = "rgba(0,0,0,0.6)"; g.lineWidth = 1;
            g.beginPath(); g.moveTo(tx, ty);
            g.lineTo(tx - 9 * ux - 5 * uy, ty - 9 * uy + 5 * ux); g.lineTo(tx - 9 * ux + 5 * uy, ty - 9 * uy - 5 * ux);
            g.closePath(); g.fill(); g.stroke();
          }
        }
      }
      g.lineCap = "butt";
    },
    uavs(r, g, c) {                    // arrowheads along the heading, numbered
      g.font = "bold 10px system-ui, sans-serif"; g.textBaseline = "middle"; g.textAlign = "center";
      for (let n = 0; n < r.n_uavs; n++) {
        const [x, y] = r.uav_xy[c.k][n], hd = r.uav_heading[c.k][n];
        const px = c.X(x), py = c.Y(y), ca = Math.cos(hd), sa = -Math.sin(hd);
        if (!r.uav_alive[c.k][n]) {
          g.strokeStyle = "#bbb"; g.lineWidth = 2;
          g.beginPath(); g.moveTo(px - 5, py - 5); g.lineTo(px + 5, py + 5); g.moveTo(px + 5, py - 5); g.lineTo(px - 5, py + 5); g.stroke();
          continue;
        }
        g.fillStyle = uavColour(n); g.strokeStyle = "#000"; g.lineWidth = 1.2;
        g.beginPath();
        g.moveTo(px + 10 * ca, py + 10 * sa);
        g.lineTo(px - 6 * ca - 5 * sa, py - 6 * sa + 5 * ca);
        g.lineTo(px - 3 * ca, py - 3 * sa);
        g.lineTo(px - 6 * ca + 5 * sa, py - 6 * sa - 5 * ca);
        g.closePath(); g.fill(); g.stroke();
        const lx = px - 13 * ca, ly = py - 13 * sa;   // the number, behind the arrow
        g.lineWidth = 3; g.strokeStyle = "rgba(0,0,0,0.85)"; g.strokeText(String(n + 1), lx, ly);
        g.fillStyle = uavColour(n); g.fillText(String(n + 1), lx, ly);
      }
      g.textAlign = "start"; g.textBaseline = "alphabetic";
    },
    threats(r, g, c) {                 // disks of kappa * R_T around declared contacts of the threat classes
      if (!view.overlays.threats || !r.threats.enabled) return;
      g.strokeStyle = THREAT_COLOUR; g.fillStyle = "rgba(255,59,48,0.10)"; g.lineWidth = 1.5;
      for (const ct of r.contacts) {
        if (ct.step > c.k || !r.threats.classes.includes(ct.cls)) continue;
        g.beginPath();
        g.arc(c.X((ct.cell[0] + 0.5) * c.cell), c.Y((ct.cell[1] + 0.5) * c.cell), r.threats.radius_km * r.geo.s, 0, 2 * Math.PI);
        g.fill(); g.stroke();
      }
    },
    contacts(r, g, c) {                // squares: true green, duplicate yellow, false red and crossed
      if (!view.overlays.contacts) return;
      for (const ct of r.contacts) {
        if (ct.step > c.k) continue;
        g.globalAlpha = ct.cls === c.L ? 1 : 0.4;
        const x = c.X(ct.cell[0] * c.cell) - 2, y = c.Y((ct.cell[1] + 1) * c.cell) - 2, d = c.cpx + 4;
        g.strokeStyle = "rgba(0,0,0,0.7)"; g.lineWidth = 4; g.strokeRect(x, y, d, d);
        g.strokeStyle = KIND_COLOURS[ct.kind]; g.lineWidth = 2; g.strokeRect(x, y, d, d);
        if (ct.kind === "false") {
          g.beginPath(); g.moveTo(x, y); g.lineTo(x + d, y + d); g.moveTo(x + d, y); g.lineTo(x, y + d); g.stroke();
        }
        g.globalAlpha = 1;
      }
    },
    truth(r, g, c) {                   // on top: white diamonds (warship filled, submarine hollow)
      if (!view.overlays.truth || !r.target_xy) return;
      for (let n = 0; n < r.target_xy[0].length; n++) {
        const pt = t => { const [x, y] = r.target_xy[t][n]; return [c.X(x), c.Y(y)]; };
        g.strokeStyle = "#ffffff";
        if (view.tail !== 0) strokeTail(g, pt, c.k, 1.2);
        const [px, py] = pt(c.k), sub = r.target_class && r.target_class[n] === 1;
        diamond(g, px, py, 7);
        g.fillStyle = "#000"; g.fill();
        diamond(g, px, py, 5.5);
        g.fillStyle = "#ffffff"; g.fill();
        if (sub) { diamond(g, px, py, 2.5); g.fillStyle = "#000"; g.fill(); }
      }
    },
    hover(r, g, c) {
      if (!view.hover) return;
      const [i, j] = view.hover;
      g.strokeStyle = "#000"; g.lineWidth = 3;
      g.strokeRect(c.X(i * c.cell), c.Y((j + 1) * c.cell), c.cpx, c.cpx);
      g.strokeStyle = "#fff"; g.lineWidth = 1.5;
      g.strokeRect(c.X(i * c.cell), c.Y((j + 1) * c.cell), c.cpx, c.cpx);
    },
  };
  function diamond(g, x, y, s) {
    g.beginPath(); g.moveTo(x, y - s); g.lineTo(x + s, y); g.lineTo(x, y + s); g.lineTo(x - s, y); g.closePath();
  }
  function drawMap(r) {
    const g = r.ctx, geo = r.geo, k = Math.min(view.step, r.steps), L = Math.min(view.layer, r.n_classes - 1);
    const c = { k, L, cell: r.cell_km, cpx: r.cell_km * geo.s,
                X: x => (x - geo.x0) * geo.s, Y: y => (geo.y1 - y) * geo.s };
    g.setTransform(DPR, 0, 0, DPR, 0, 0);
    g.fillStyle = "#23272e";
    g.fillRect(0, 0, geo.w, geo.h);
    for (const name of LAYER_ORDER) LAYERS[name](r, g, c);
    g.font = "12px system-ui, sans-serif";
    const u = shownUav(r);
    const whose = !r.own ? "" : (u >= 0 ? ` · UAV ${u + 1}'s map` : " · fleet view (mean of the UAVs' maps)");
    const label = `${CLASSES[L]} layer${whose} · step ${k}${view.step > r.steps ? " (episode over)" : ""}`;
    const w = g.measureText(label).width;
    g.fillStyle = "rgba(0,0,0,0.65)"; g.fillRect(4, 4, w + 12, 18);
    g.fillStyle = "#fff"; g.fillText(label, 10, 17);
  }

  // ------------------------------------------------------------------ drawing: the panel
  const fmtP = p => (p === null || p === undefined) ? "—" : (p <= 0 ? "< 1e-9" : (p >= 0.01 ? p.toFixed(4) : p.toExponential(3)));
  const fmtTime = s => { const m = Math.floor(s / 60), ss = Math.round(s - 60 * m); return `${m}:${String(ss).padStart(2, "0")}`; };
  const fmtMs = ms => (ms >= 1000 ? `${(ms / 1000).toFixed(1)} s` : `${ms.toFixed(ms >= 100 ? 0 : 2)} ms`);
  const esc = s => String(s).replace(/[&<>"]/g, ch => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[ch]));
  // compass course, clockwise from north, in whole degrees 0..359 (rounded before the wrap)
  const course = rad => ((Math.round(90 - rad * 180 / Math.PI) % 360) + 360) % 360;
  function linkText(r, pairs) {        // "1↔2 · 3→4": both ways, one way
    if (!pairs.length) return view.step === 0 ? "— (no exchange before step 1)" : "none at this step";
    const n = r.n_uavs, on = new Set(pairs.map(([u, v]) => u * n + v)), out = [];
    for (const [u, v] of pairs) {
      if (on.has(v * n + u)) { if (u < v) out.push(`${u + 1}↔${v + 1}`); } else out.push(`${u + 1}→${v + 1}`);
    }
    return `${out.join(" · ")} <span class="h">(${pairs.length} message${pairs.length > 1 ? "s" : ""})</span>`;
  }
  function drawPanel(r, ri) {
    const s = runState(r, view.step), k = s.step;
    const prev = k > 0 ? runState(r, k - 1) : null;
    const delta = (a, b) => (prev && a !== null && b !== null && a > b ? ` <b>+${a - b}</b>` : "");
    let rule = "none";
    if (s.rules_applied.length) {
      rule = `<b>${s.rules_applied.map(esc).join(" + ")}</b> applied at this step`;
    } else if (s.active_rule) {
      rule = esc(s.active_rules.join(" + ")) + (s.rule_since !== null ? ` (applied at step ${s.rule_since})` : "");
    }
    let plan = "—";
    if (s.plan_ms !== null) {
      plan = `${fmtMs(s.plan_ms)} · ${s.evaluations ?? "—"} evaluations` +
        (s.utility !== null && s.utility !== undefined ? ` · utility ${s.utility.toFixed(3)}` : "");
    }
    const rows = [
      ["step", `${k} / ${r.steps}${s.ended ? " — episode over" : ""} · t = ${fmtTime(s.time_s)} (${(r.dt_s).toFixed(0)} s/step)`],
      ["declared", `${s.declared ?? "—"} / ${r.n_targets}${delta(s.declared, prev && prev.declared)}`],
      ["first detected", `${s.detected ?? "—"} / ${r.n_targets}${delta(s.detected, prev && prev.detected)}`],
      ["false contacts", `${s.false_contacts}${delta(s.false_contacts, prev && prev.false_contacts)} · duplicates ${s.duplicates}`],
      ["rule", rule],
      ["plan (step k)", plan],
    ];
    if (r.own) rows.push(["links", linkText(r, s.links)]);
    if (s.compile_ms) {
      rows.push(["compile", `<span class="compile">${fmtMs(s.compile_ms)} compiling or loading numba kernels ` +
        "(first call; not planning)</span>"]);
    } else if (s.compile_ms === null && k === 0 && s.plan_ms !== null) {
      rows.push(["compile", '<span class="compile">not recorded in this trace: step 0 may include compiling</span>']);
    }
    let html = RUNS.length > 1
      ? `<h3><span class="swatch" style="background:${RUN_COLOURS[ri]}"></span>${esc(r.label)}</h3>` : "";
    html += "<table>" + rows.map(([a, b]) => `<tr><td>${a}</td><td>${b}</td></tr>`).join("") + "</table>";
    html += '<table class="uavs"><tr><td>UAV</td><td>x, y km</td><td title="compass: clockwise from north">course</td><td>next turn</td><td></td></tr>';
    for (let n = 0; n < r.n_uavs; n++) {
      const [x, y] = r.uav_xy[k][n];
      const turn = r.turn_deg && k < r.steps && r.uav_alive[k][n] ? r.turn_deg[k][n] : null;
      const tt = turn === null ? "—" : (Math.round(turn) === 0 ? "straight" : (turn > 0 ? `left ${turn.toFixed(0)}°` : `right ${(-turn).toFixed(0)}°`));
      html += `<tr><td><span class="dot" style="background:${uavColour(n)}"></span> ${n + 1}</td>` +
        `<td>${x.toFixed(2)}, ${y.toFixed(2)}</td><td>${course(r.uav_heading[k][n])}°</td><td>${tt}</td>` +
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
  const chart = { el: $("chart"), pad: { l: 26, r: 10, t: 6, b: 18 }, w: 300, h: 120 };
  function drawChart() {
    const c = chart.el, g = c.getContext("2d"), W = chart.w, H = chart.h, p = chart.pad;
    g.setTransform(DPR, 0, 0, DPR, 0, 0);
    g.clearRect(0, 0, W, H);
    const ymax = Math.max(1, ...RUNS.map(r => r.n_targets));
    const X = t => p.l + (W - p.l - p.r) * (STEPS ? t / STEPS : 0), Y = v => H - p.b - (H - p.t - p.b) * v / ymax;
    g.strokeStyle = "#343b45"; g.fillStyle = "#9aa3ad"; g.font = "11px system-ui, sans-serif"; g.lineWidth = 1;
    for (let v = 0; v <= ymax; v++) {
      g.beginPath(); g.moveTo(p.l, Y(v)); g.lineTo(W - p.r, Y(v)); g.stroke();
      g.fillText(String(v), p.l - 12, Y(v) + 4);
    }
    const room = (W - p.l - p.r) / 40;   // about one label per 40 px
    const tickStep = [1, 2, 5, 10, 20, 25, 50, 100, 200, 250, 500, 1000].find(d => STEPS / d <= room) || 1000;
    g.textAlign = "center";
    for (let t = 0; t <= STEPS; t += tickStep) g.fillText(String(t), X(t), H - 5);
    g.textAlign = "start";
    RUNS.forEach((r, ri) => {
      g.strokeStyle = RUN_COLOURS[ri];
      for (const [series, dash] of [[r.found_by_step, []], [r.detected_by_step, [5, 4]]]) {
        if (!series) continue;
        g.setLineDash(dash); g.lineWidth = 2;
        g.beginPath();
        series.forEach((v, t) => {
          const off = RUNS.length > 1 ? (ri ? 1.5 : -1.5) : 0;   // two runs on one count stay apart
          if (t === 0) { g.moveTo(X(0), Y(v) + off); return; }
          g.lineTo(X(t), Y(series[t - 1]) + off); g.lineTo(X(t), Y(v) + off);   // steps, not slopes
        });
        g.stroke();
      }
      g.setLineDash([]);
    });
    g.strokeStyle = "#ffb347"; g.lineWidth = 1.5;
    g.beginPath(); g.moveTo(X(view.step), p.t); g.lineTo(X(view.step), H - p.b); g.stroke();
    if (RUNS.length > 1) {
      RUNS.forEach((r, ri) => { g.fillStyle = RUN_COLOURS[ri]; g.fillText(r.label, p.l + 8, p.t + 12 + 14 * ri); });
    }
  }
  function setupChart() {
    const pick = ev => {
      const rect = chart.el.getBoundingClientRect(), p = chart.pad;
      const u = (ev.clientX - rect.left - p.l) / (chart.w - p.l - p.r);
      stop(); setStep(Math.round(u * STEPS));
    };
    let drag = false;
    chart.el.addEventListener("mousedown", ev => { drag = true; pick(ev); });
    window.addEventListener("mouseup", () => { drag = false; });
    chart.el.addEventListener("mousemove", ev => { if (drag) pick(ev); });
  }
  function drawColourbar(W) {
    // the colour bar, with a triangle on the left when the smallest values are clipped to its end
    const c = $("colourbar"), H = 30, clipped = LOG_LO > DATA.colour.log_min;
    c.width = W * DPR; c.height = H * DPR; c.style.width = W + "px"; c.style.height = H + "px";
    const g = c.getContext("2d");
    g.setTransform(DPR, 0, 0, DPR, 0, 0);
    const x0 = clipped ? 14 : 6, x1 = W - 14, bw = x1 - x0;
    for (let x = 0; x < bw; x++) {
      const col = LUT[Math.round(x / (bw - 1) * 255)];
      g.fillStyle = `rgb(${col[0]},${col[1]},${col[2]})`; g.fillRect(x0 + x, 2, 1, 10);
    }
    g.strokeStyle = "#4a5562"; g.lineWidth = 1; g.strokeRect(x0 - 0.5, 1.5, bw + 1, 11);
    if (clipped) {
      g.fillStyle = `rgb(${LUT[0].join(",")})`;
      g.beginPath(); g.moveTo(x0 - 1, 2); g.lineTo(x0 - 10, 7); g.lineTo(x0 - 1, 12); g.closePath(); g.fill();
      g.stroke();
    }
    g.fillStyle = "#9aa3ad"; g.font = "11px system-ui, sans-serif"; g.textAlign = "center";
    const decades = LOG_HI - LOG_LO, every = decades > 6 ? 2 : 1;
    for (let d = Math.ceil(LOG_LO); d <= LOG_HI; d += every) {
      const x = x0 + (d - LOG_LO) / decades * bw;
      g.fillRect(x - 0.5, 12, 1, 3);
      const lab = d === 0 ? "1" : `1e${d}`;
      g.fillText(d === LOG_LO && clipped ? "≤ " + lab : lab, d === LOG_LO && clipped ? x + 4 : x, 26);
    }
    g.textAlign = "start";
    c.title = "TPM probability per cell, log scale" +
      (clipped ? `; values below 1e${LOG_LO} (down to 1e${DATA.colour.log_min}) are drawn as 1e${LOG_LO}` : "");
  }
  const svg = (w, body) => `<svg width="${w}" height="12" viewBox="0 0 ${w} 12">${body}</svg>`;
  function buildKeys() {
    const clipped = LOG_LO > DATA.colour.log_min;
    const uavs = RUNS[0].n_uavs;
    const keys = [
      [svg(16, `<rect x="1" y="1" width="14" height="10" fill="rgba(255,159,28,0.16)" stroke="${REGION_COLOUR}" stroke-width="1.6"/>`), "hp region"],
      [svg(16, `<rect x="1" y="1" width="14" height="10" fill="none" stroke="${REGION_COLOUR}" stroke-width="1.6" stroke-dasharray="5 3"/>`), "mp region"],
      [svg(16, `<rect x="1" y="1" width="14" height="10" fill="none" stroke="${REGION_COLOUR}" stroke-width="1.6" stroke-dasharray="1.5 2.5"/>`), "lp region"],
      [svg(16, '<rect x="1" y="1" width="14" height="10" fill="none" stroke="#888"/><path d="M1 11L7 1M7 11L13 1M12 11L15 6" stroke="#ddd"/>'), "search mask"],
      [svg(16, `<circle cx="8" cy="6" r="5" fill="rgba(255,59,48,0.15)" stroke="${THREAT_COLOUR}" stroke-width="1.5"/>`), "threat disk"],
      [svg(16, '<path d="M3 6H13M8 1V11" stroke="#fff" stroke-width="1.5"/>'), "report"],
      ...["true", "duplicate", "false"].map(kd => [svg(16, `<rect x="2" y="1" width="10" height="10" fill="none" stroke="${KIND_COLOURS[kd]}" stroke-width="2"/>` +
        (kd === "false" ? `<path d="M2 1L12 11M12 1L2 11" stroke="${KIND_COLOURS[kd]}" stroke-width="1.5"/>` : "")), `${kd}${kd === "duplicate" ? "" : " contact"}`]),
      [svg(16, '<path d="M8 0L14 6L8 12L2 6Z" fill="#fff" stroke="#000"/>'), "warship (truth)"],
      [svg(16, '<path d="M8 0L14 6L8 12L2 6Z" fill="#fff" stroke="#000"/><path d="M8 3.5L10.5 6L8 8.5L5.5 6Z" fill="#000"/>'), "sub (truth)"],
      [svg(12 * Math.min(uavs, 8), [...Array(Math.min(uavs, 8)).keys()].map(n =>
        `<path d="M${12 * n + 11} 6L${12 * n + 2} 1.5L${12 * n + 4.5} 6L${12 * n + 2} 10.5Z" fill="${uavColour(n)}" stroke="#000" stroke-width="0.8"/>`).join("")),
       uavs > 1 ? `UAVs 1–${uavs}` : "UAV"],
      [svg(16, `<path d="M0 6H16" stroke="${uavColour(0)}" stroke-width="1.5" stroke-dasharray="4 3"/>`), "planned path"],
      [svg(16, `<path d="M0 9L8 6" stroke="${uavColour(0)}" stroke-width="2" opacity="0.3"/><path d="M8 6L16 3" stroke="${uavColour(0)}" stroke-width="2"/>`), "track, fading"],
    ];
    if (OWN) {
      const line = dash => `<path d="M1 6H15" stroke="rgba(0,0,0,0.6)" stroke-width="4" stroke-dasharray="${dash}"/>` +
        `<path d="M1 6H15" stroke="${LINK_COLOUR}" stroke-width="1.6" stroke-dasharray="${dash}"/>`;
      keys.push([svg(16, line("none")), "link, both ways"],
                [svg(16, line("5 4") + `<path d="M15 6L10 3V9Z" fill="${LINK_COLOUR}"/>`), "link, one way"]);
    }
    $("keys").innerHTML = keys.map(([s, t]) => `<div>${s}${t}</div>`).join("") +
      `<div class="wide">grey: TPM probability, log scale${clipped ? `; values below 1e${LOG_LO} drawn as 1e${LOG_LO} (◀)` : ""}</div>`;
  }

  // ------------------------------------------------------------------ hover
  const tip = $("tip");
  function showTip() {
    if (!view.hover || !view.mouse) { tip.style.display = "none"; return; }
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
        if (ri.p_uav) {
          html += `<div class="h">&nbsp; ${shownUav(r) >= 0 ? `UAV ${shownUav(r) + 1}'s map; ` : "mean of "}` +
            ri.p_uav.map((pu, u) => `<span style="color:${uavColour(u)}">U${u + 1}</span> ${fmtP(pu[c])}`).join(" · ") + "</div>";
        }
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
    const w = tip.offsetWidth, h = tip.offsetHeight, [mx, my] = view.mouse;
    let x = mx + 16, y = my + 16;
    if (x + w > window.innerWidth - 4) x = mx - w - 12;
    if (y + h > window.innerHeight - 4) y = my - h - 12;
    tip.style.left = Math.max(2, x) + "px"; tip.style.top = Math.max(2, y) + "px";
  }

  // ------------------------------------------------------------------ layout
  // The page fills the window: the maps take the height left under the controls (square cells,
  // as large as the width allows), the panels and the discovery chart take the rest.  Nothing
  // scrolls at 1280 x 720 or larger; each panel scrolls inside its own box if it must.
  const GAP = 8, PADX = 10, PADY = 8, CARD = 12, TITLE = 18;
  function layout() {
    // the key hint closes the controls' second row; when it would wrap onto a row of its own it
    // is left out (the legend's help and the buttons' tooltips name the keys too)
    const kh = $("keyhint");
    kh.style.display = "";
    if (kh.getBoundingClientRect().top > $("layers").getBoundingClientRect().top + 4) kh.style.display = "none";
    const main = $("main"), W = document.documentElement.clientWidth, H = window.innerHeight;
    const top = Math.round(main.getBoundingClientRect().top + window.scrollY);
    const avail = Math.max(360, H - top - 2 * PADY);          // height for the grid
    const innerW = Math.max(900, W - 2 * PADX);
    const aw = Math.max(...RUNS.map(r => r.airspace_km[1] - r.airspace_km[0]));
    const ah = Math.max(...RUNS.map(r => r.airspace_km[3] - r.airspace_km[2]));
    let scale, cols, areas, legendW, rowsOf;
    // a panel's height: its rows, one line per UAV and three lines of events
    const panelH = Math.min(Math.round(avail * 0.5), 16 * (11 + (OWN ? 1 : 0) + Math.max(...RUNS.map(r => r.n_uavs))) + CARD);
    if (RUNS.length === 1) {
      const sideMin = 340;
      scale = Math.min((avail - CARD - TITLE) / ah, (innerW - GAP - sideMin - CARD) / aw);
      const mapW = Math.floor(aw * scale) + CARD;
      const sideW = innerW - mapW - GAP;
      if (sideW >= 600) {              // panel and legend side by side, the chart under both
        const panelW = Math.min(480, Math.round(sideW * 0.56));
        cols = [mapW, panelW, sideW - panelW - GAP];
        areas = ['"m0 side legend"', '"m0 chart chart"'];
        legendW = cols[2] - CARD;
        rowsOf = legH => { const top = Math.max(panelH, legH); return [top, avail - top - GAP]; };
      } else {                          // panel, chart and legend stacked
        cols = [mapW, sideW];
        legendW = sideW - CARD;
        areas = ['"m0 side"', '"m0 chart"', '"m0 legend"'];
        rowsOf = legH => [panelH, avail - panelH - legH - 2 * GAP, legH];
      }
    } else {
      const sideMin = Math.max(330, Math.min(470, Math.round(innerW * 0.27)));
      const chartMin = 150;
      scale = Math.min((avail - CARD - TITLE - GAP - chartMin) / ah, ((innerW - sideMin - 2 * GAP) / 2 - CARD) / aw);
      const mapW = Math.floor(aw * scale) + CARD, mapH = Math.floor(ah * scale) + CARD + TITLE;
      const sideW = innerW - 2 * mapW - 2 * GAP;          // the panels take the width the maps leave
      legendW = Math.max(350, Math.min(440, Math.round(mapW * 0.8)));
      cols = [mapW, mapW - legendW - GAP, legendW, sideW];
      areas = ['"m0 m1 m1 side"', '"chart chart legend side"'];
      legendW -= CARD;
      rowsOf = () => [mapH, avail - mapH - GAP];
    }
    main.style.gridTemplateColumns = cols.map(c => c + "px").join(" ");
    main.style.gridTemplateAreas = areas.join(" ");
    RUNS.forEach((r, ri) => {
      const [x0, x1, y0, y1] = r.airspace_km;
      const w = Math.round((x1 - x0) * scale), h = Math.round((y1 - y0) * scale);
      r.geo = { x0, x1, y0, y1, s: scale, w, h };
      r.canvas.width = w * DPR; r.canvas.height = h * DPR;
      r.canvas.style.width = w + "px"; r.canvas.style.height = h + "px";
    });
    drawColourbar(Math.max(200, Math.min(420, legendW)));
    // the legend's own height at its width (the map cards span the rows: measure without them)
    const leg = $("legend"), help = leg.querySelector(".help");
    help.style.display = "";
    const cards = RUNS.map((r, ri) => $(`card-${ri}`));
    cards.forEach(c => { c.style.display = "none"; });
    main.style.height = "auto";
    main.style.gridTemplateRows = areas.map(() => "auto").join(" ");
    const legH = leg.offsetHeight;
    cards.forEach(c => { c.style.display = ""; });
    const rows = rowsOf(legH);
    main.style.gridTemplateRows = rows.map(h => h + "px").join(" ");
    main.style.height = avail + "px";
    if (leg.scrollHeight > leg.clientHeight + 1) help.style.display = "none";   // the keys are in the controls too
    const box = $("chart-box"), head = box.querySelector("h3");
    chart.w = Math.max(200, box.clientWidth - CARD);
    chart.h = Math.max(80, box.clientHeight - CARD - head.offsetHeight - 4);
    chart.el.width = chart.w * DPR; chart.el.height = chart.h * DPR;
    chart.el.style.width = chart.w + "px"; chart.el.style.height = chart.h + "px";
  }

  // ------------------------------------------------------------------ controls
  function render() {
    RUNS.forEach((r, ri) => { drawMap(r); drawPanel(r, ri); });
    drawChart();
    const sl = $("slider");
    if (sl.value !== String(view.step)) sl.value = String(view.step);
    $("stepbox").textContent = `step ${view.step} / ${STEPS}`;
    $("b-play").innerHTML = view.playing ? "&#x275A;&#x275A; pause" : "&#x25B6; play";
    if (view.hover) showTip();          // the hover box follows the step, however it changed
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
  function stop() { view.playing = false; }   // stop playing without drawing (the caller draws)
  function pause() { stop(); render(); }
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
  function setMap(m) {
    const u = m === "fleet" || m === null || m === -1 ? -1 : Number(m);
    if (!(u === -1 || (Number.isInteger(u) && u >= 0 && u < MAP_UAVS))) {
      throw new Error(`map: expected "fleet" or a UAV 0..${MAP_UAVS - 1} (a run with a map per UAV), got ${m}`);
    }
    view.map = u;
    $("mapof").value = u < 0 ? "fleet" : String(u);
    render();
    return u < 0 ? "fleet" : u;
  }
  function setTail(n) {
    const v = n === "all" || n === null || n === Infinity ? -1 : Math.round(Number(n));
    if (!(v === -1 || v >= 0)) throw new Error(`tail: expected a number of steps >= 0 or "all", got ${n}`);
    view.tail = v;
    const sel = $("tail");
    if (![...sel.options].some(o => Number(o.value) === v)) {
      const o = document.createElement("option"); o.value = String(v); o.textContent = String(v); sel.appendChild(o);
    }
    sel.value = String(v);
    render();
    return v;
  }
  const eventSteps = () => [...new Set(RUNS.flatMap(r => [...r.eventSteps]))].sort((a, b) => a - b);
  function jumpEvent(dir) {
    const ev = eventSteps();
    const t = dir > 0 ? ev.find(s => s > view.step) : ev.reverse().find(s => s < view.step);
    if (t !== undefined) setStep(t);
  }
  function buildTicks() {
    // one row per run: contacts (coloured by kind) on top, rule events (orange) below
    const ticks = $("ticks");
    const pos = s => `calc(7px + (100% - 14px) * ${STEPS ? s / STEPS : 0})`;
    RUNS.forEach((r, ri) => {
      const row = document.createElement("div");
      row.className = "tickrow"; row.id = `ticks-${ri}`;
      row.title = r.label;
      row.innerHTML = `<div class="lane"></div><div class="who" style="background:${RUN_COLOURS[ri]}"></div>`;
      for (const c of r.contacts) {
        const m = document.createElement("span");
        m.className = "t c"; m.style.left = pos(c.step); m.style.background = KIND_COLOURS[c.kind];
        m.title = `${r.label} · step ${c.step}: ${c.kind} contact`;
        row.appendChild(m);
      }
      for (const e of r.rule_events) {
        const m = document.createElement("span");
        m.className = "t r"; m.style.left = pos(e.step);
        m.title = `${r.label} · step ${e.step}: rule ${e.rule}`;
        row.appendChild(m);
      }
      ticks.appendChild(row);
    });
  }
  function setupControls() {
    const sl = $("slider");
    sl.max = String(STEPS);
    // read the slider's value before anything redraws (a redraw writes the step back into it)
    sl.addEventListener("input", () => { const v = sl.value; stop(); setStep(v); });
    $("b-first").onclick = () => { stop(); setStep(0); };
    $("b-prev").onclick = () => { stop(); setStep(view.step - 1); };
    $("b-next").onclick = () => { stop(); setStep(view.step + 1); };
    $("b-last").onclick = () => { stop(); setStep(STEPS); };
    $("b-play").onclick = () => (view.playing ? pause() : play());
    $("b-pev").onclick = () => { stop(); jumpEvent(-1); };
    $("b-nev").onclick = () => { stop(); jumpEvent(1); };
    $("speed").onchange = ev => { view.speed = Number(ev.target.value); };
    $("tail").onchange = ev => setTail(ev.target.value);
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
    if (OWN) {                          // a map per UAV: the map picker and the links' switch
      const sel = $("mapof");
      sel.innerHTML = '<option value="fleet">fleet view</option>' +
        [...Array(MAP_UAVS).keys()].map(u => `<option value="${u}">UAV ${u + 1}</option>`).join("");
      sel.onchange = ev => setMap(ev.target.value);
      $("own-group").style.display = "";
      $("o-regions").parentElement.title = "under own beliefs the trace holds UAV 1's rule regions only: " +
        "they are drawn on UAV 1's map";
      $("keyhint").textContent += " M";
      $("keyhint").title += "; M next map (fleet view, UAV 1..N)";
      const help = $("legend").querySelector(".help");
      help.innerHTML = help.innerHTML.replace(/truth\.\s*$/, "truth, <kbd>M</kbd> next map.");
    }
    buildTicks();
    document.addEventListener("keydown", ev => {
      if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
      const big = ev.shiftKey ? 10 : 1;
      const keys = {
        ArrowLeft: () => { stop(); setStep(view.step - big); },
        ArrowRight: () => { stop(); setStep(view.step + big); },
        PageUp: () => { stop(); setStep(view.step - 10); },
        PageDown: () => { stop(); setStep(view.step + 10); },
        Home: () => { stop(); setStep(0); },
        End: () => { stop(); setStep(STEPS); },
        " ": () => (view.playing ? pause() : play()),
        "[": () => { stop(); jumpEvent(-1); },
        "]": () => { stop(); jumpEvent(1); },
        l: () => setLayer((view.layer + 1) % NCLS), L: () => setLayer((view.layer + 1) % NCLS),
        t: () => setOverlay("truth", !view.overlays.truth), T: () => setOverlay("truth", !view.overlays.truth),
      };
      if (OWN) keys.m = keys.M = () => setMap(view.map + 1 >= MAP_UAVS ? "fleet" : view.map + 1);
      const f = keys[ev.key];
      if (!f) return;
      if (ev.target && ev.target.tagName === "SELECT") return;
      ev.preventDefault();
      f();
    });
    let pending = false;
    window.addEventListener("resize", () => {
      if (pending) return;
      pending = true;
      requestAnimationFrame(() => { pending = false; layout(); render(); });
    });
  }
  function setupRuns() {
    const main = $("main");
    RUNS.forEach((r, ri) => {
      const card = document.createElement("div");
      card.className = "card run"; card.id = `card-${ri}`;
      card.style.gridArea = `m${ri}`;
      card.innerHTML = `<h2><span class="swatch" style="background:${RUN_COLOURS[ri]}"></span>${esc(r.label)}</h2>`;
      const cv = document.createElement("canvas");
      cv.className = "map"; cv.id = `map-${ri}`;
      r.canvas = cv; r.ctx = cv.getContext("2d");
      r.off = document.createElement("canvas"); r.off.width = r.nx; r.off.height = r.ny;
      r.offctx = r.off.getContext("2d");
      card.appendChild(cv);
      main.insertBefore(card, $("side"));
      const panel = document.createElement("div");
      panel.className = "card stats"; panel.id = `panel-${ri}`;
      r.panel = panel;
      $("side").appendChild(panel);
      const hover = ev => {
        const rect = cv.getBoundingClientRect();
        const x = r.geo.x0 + (ev.clientX - rect.left) / r.geo.s, y = r.geo.y1 - (ev.clientY - rect.top) / r.geo.s;
        const i = Math.floor(x / r.cell_km), j = Math.floor(y / r.cell_km);
        const inside = i >= 0 && j >= 0 && i < r.nx && j < r.ny;
        const h = inside ? [i, j] : null;
        view.mouse = [ev.clientX, ev.clientY];
        if (String(h) !== String(view.hover)) { view.hover = h; RUNS.forEach(drawMap); }
        showTip();
      };
      cv.addEventListener("mousemove", hover);
      cv.addEventListener("mouseleave", () => {
        view.hover = null; view.mouse = null; tip.style.display = "none"; RUNS.forEach(drawMap);
      });
    });
    $("side").style.gridArea = "side";
    $("chart-box").style.gridArea = "chart";
    $("legend").style.gridArea = "legend";
    const sub = [];
    if (DATA.world) sub.push(DATA.world.same ? `comparing two runs on ${DATA.world.note}`
                                             : `<span class="warn">warning: ${esc(DATA.world.note)}</span>`);
    const r0 = RUNS[0];
    sub.push(`${r0.nx} × ${r0.ny} cells of ${r0.cell_km} km · ${r0.n_uavs} UAVs · ${r0.n_targets} targets · ` +
             `${STEPS} steps of ${r0.dt_s.toFixed(0)} s`);
    $("subtitle").innerHTML = sub.join(" · ");
    $("subtitle").title = $("subtitle").textContent;
  }

  async function start() {
    if (typeof DecompressionStream === "undefined") {
      throw new Error("this browser lacks DecompressionStream (use a current Chromium, Firefox or Safari)");
    }
    for (const r of RUNS) await prepare(r);
    setupRuns(); setupControls(); setupChart(); buildKeys();
    layout();
    render();
    const api = {
      steps: STEPS, runs: RUNS.length, ready: true, readyMs: performance.now(),
      setStep, state, play, pause, setLayer, setOverlay, setTail, setMap, events,
      cell: cellInfo, get step() { return view.step; },
      layerOrder: LAYER_ORDER.slice(),
      palette: { uavs: UAV_COLOURS.slice(), meanings: Object.assign({}, MEANING_COLOURS) },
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
