// The ehps-hil dashboard page: reads /events (Server-Sent Events, at most 30 updates/s per rig),
// keeps the last 10 s of each series per rig and draws them on <canvas>. No library, no network
// access besides this server. window.ehps holds what the page shows, for tests and the console.
'use strict';

const WINDOW_S = 10;
const MAX_DELAYS = 20000;

// What the page shows, for tests: the selected rig's latest values, in SI as received.
const ehps = (window.ehps = {
  rig: null, rigs: [], connected: false, updates: 0, messages: 0,
  x_m: null, x_ref_m: null, error_m: null, p1_pa: null, p2_pa: null, speed_rad_s: null, bus_load: null,
  t: {}, plant_state: null, controller_state: null, plant_trip_cause: null, controller_trip_cause: null,
  plant_faults: [], controller_faults: [], algorithm: null,
  loss_rate: null, received: 0, lost: 0, last_sample_t_s: null, delay_ms: null, delays_ms: [],
});

// Per rig: series buffers ({t, v, min, max} in time order) and the last update's other fields.
const rigs = new Map();

function rigData(name) {
  let r = rigs.get(name);
  if (!r) {
    r = { series: {}, latest: {}, last: null, updates: 0, tEnd: 0 };
    rigs.set(name, r);
  }
  return r;
}

const $ = (id) => document.getElementById(id);
const fmt = (v, scale, digits) => (v === null || v === undefined ? '–' : (v * scale).toFixed(digits));

const PLOTS = [
  { id: 'plot_position', lines: [['x_ref_m', '#9a9fa6', 'x_ref'], ['x_m', '#1565c0', 'x']], scale: 1e3 },
  { id: 'plot_error', lines: [['error_m', '#c62828', 'error']], scale: 1e3, zero: true },
  { id: 'plot_pressure', lines: [['p1_pa', '#2e7d32', 'p1'], ['p2_pa', '#ef6c00', 'p2']], scale: 1e-5 },
  { id: 'plot_speed', lines: [['speed_rad_s', '#6a1b9a', 'speed']], scale: 1, zero: true },
  { id: 'plot_bus', lines: [['bus_load', '#00838f', 'load']], scale: 100, floor0: true },
];

// --- incoming data -------------------------------------------------------------------------

function onRigs(list) {
  ehps.rigs = list.map((r) => r.rig);
  const select = $('rig');
  const current = ehps.rig;
  select.textContent = '';
  for (const r of list) {
    const o = document.createElement('option');
    o.value = r.rig;
    o.textContent = r.rig + (r.alive ? '' : ' (no gateway token)');
    select.appendChild(o);
    rigData(r.rig).alive = r.alive;
  }
  if (current === null || !ehps.rigs.includes(current)) {
    const wanted = new URLSearchParams(location.hash.slice(1)).get('rig');
    selectRig(ehps.rigs.includes(wanted) ? wanted : ehps.rigs[0] ?? null);
  } else {
    select.value = current;
    showAlive();
  }
}

function onUpdate(u) {
  const r = rigData(u.rig);
  for (const [name, p] of Object.entries(u.series)) {
    let buf = r.series[name];
    if (!buf) buf = r.series[name] = [];
    if (buf.length && p.t_s <= buf[buf.length - 1].t) {
      if (p.t_s < buf[buf.length - 1].t - 1) {
        // the rig restarted: a fresh window, measured from the new times
        buf.length = 0;
        r.tEnd = p.t_s;
      } else continue; // already have it (a snapshot after a reconnect)
    }
    buf.push({ t: p.t_s, v: p.v, min: p.min, max: p.max });
    r.latest[name] = p;
    if (p.t_s > r.tEnd) r.tEnd = p.t_s;
  }
  for (const buf of Object.values(r.series)) {
    let drop = 0;
    while (drop < buf.length && buf[drop].t < r.tEnd - WINDOW_S - 1) drop++;
    if (drop) buf.splice(0, drop);
  }
  r.last = u;
  if (!u.snapshot) r.updates++;
  if (u.rig === ehps.rig) {
    showNumbers(r);
    const x = u.series.x_m;
    if (x && !u.snapshot) {
      const d = Date.now() - x.t_s * 1000;
      ehps.delay_ms = d;
      ehps.delays_ms.push(d);
      if (ehps.delays_ms.length > MAX_DELAYS) ehps.delays_ms.splice(0, ehps.delays_ms.length - MAX_DELAYS);
    }
    dirty = true;
  }
}

function selectRig(name) {
  ehps.rig = name;
  $('rig').value = name ?? '';
  if (name !== null) history.replaceState(null, '', '#rig=' + encodeURIComponent(name));
  const r = name === null ? null : rigData(name);
  for (const k of ['x_m', 'x_ref_m', 'error_m', 'p1_pa', 'p2_pa', 'speed_rad_s', 'bus_load']) ehps[k] = null;
  ehps.t = {};
  ehps.delays_ms = [];
  ehps.delay_ms = null;
  if (r) showNumbers(r);
  showAlive();
  dirty = true;
}

function showAlive() {
  const r = ehps.rig === null ? null : rigs.get(ehps.rig);
  const badge = $('rig_alive');
  const alive = !!(r && r.alive);
  badge.textContent = r ? (alive ? 'gateway alive' : 'no token') : 'no rig yet';
  badge.className = 'badge' + (alive ? ' alive' : '');
}

function showState(node, view) {
  const el = $(node + '_state');
  const state = view ? view.state : null;
  ehps[node + '_state'] = state;
  ehps[node + '_trip_cause'] = view ? view.trip_cause : null;
  ehps[node + '_faults'] = view ? view.faults : [];
  el.textContent = state ?? '–';
  el.className = 'value state' + (state ? ' state-' + state : '');
  const extra = [];
  if (view && view.trip_cause !== 'none') extra.push('trip: ' + view.trip_cause);
  if (view && view.faults.length) extra.push('faults: ' + view.faults.join(', '));
  $(node + '_faults').textContent = extra.join(' · ');
}

function showNumbers(r) {
  const l = r.latest;
  for (const [k, p] of Object.entries(l)) {
    ehps[k] = p.v;
    ehps.t[k] = p.t_s;
  }
  ehps.last_sample_t_s = l.x_m ? l.x_m.t_s : null;
  const v = (k) => (l[k] ? l[k].v : null);
  $('x_m').textContent = fmt(v('x_m'), 1e3, 3) + ' mm';
  $('x_ref_m').textContent = fmt(v('x_ref_m'), 1e3, 3) + ' mm';
  $('error_m').textContent = fmt(v('error_m'), 1e3, 4) + ' mm';
  $('p1_pa').textContent = fmt(v('p1_pa'), 1e-5, 2) + ' bar';
  $('p2_pa').textContent = fmt(v('p2_pa'), 1e-5, 2) + ' bar';
  $('speed_rad_s').textContent = fmt(v('speed_rad_s'), 1, 3) + ' rad/s';
  $('bus_load').textContent = fmt(v('bus_load'), 100, 1) + ' %';
  const u = r.last;
  ehps.updates = r.updates;
  $('updates').textContent = String(r.updates);
  if (!u) {
    // a rig known only from its token: nothing of the previous rig stays on show
    showState('plant', null);
    showState('controller', null);
    ehps.algorithm = null;
    $('algorithm').textContent = '–';
    ehps.loss_rate = null;
    ehps.received = 0;
    ehps.lost = 0;
    $('loss_rate').textContent = '–';
    $('loss_counts').textContent = '';
    return;
  }
  showState('plant', u.plant);
  showState('controller', u.controller);
  ehps.algorithm = u.algorithm;
  $('algorithm').textContent = u.algorithm ?? (u.drive_state ? 'drive ' + u.drive_state : '–');
  ehps.loss_rate = u.loss.rate;
  ehps.received = u.loss.received;
  ehps.lost = u.loss.lost;
  $('loss_rate').textContent = (u.loss.rate * 100).toFixed(3) + ' %';
  $('loss_counts').textContent = u.loss.lost + ' lost of ' + (u.loss.received + u.loss.lost);
  $('loss_by_key').textContent = Object.entries(u.loss.by_key)
    .map(([k, c]) => k + ' ' + c.lost + '/' + (c.received + c.lost))
    .join(' · ');
  if (ehps.delays_ms.length) {
    const recent = ehps.delays_ms.slice(-60).sort((a, b) => a - b);
    $('delay_ms').textContent = recent[recent.length >> 1].toFixed(0) + ' ms';
  }
}

// --- plots ---------------------------------------------------------------------------------

function niceStep(range, count) {
  const raw = range / count;
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const f = raw / mag;
  return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
}

function drawPlot(plot, r) {
  const canvas = $(plot.id);
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = canvas.getContext('2d');
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  const left = 52, right = 8, top = 6, bottom = 18;
  const pw = w - left - right, ph = h - top - bottom;
  ctx.font = '11px system-ui, sans-serif';
  ctx.fillStyle = '#6b7480';
  if (!r || r.tEnd === 0) {
    ctx.fillText('waiting for data…', left + 8, top + 16);
    return;
  }
  const t1 = r.tEnd, t0 = t1 - WINDOW_S;
  let lo = Infinity, hi = -Infinity;
  for (const [k] of plot.lines) {
    for (const p of r.series[k] || []) {
      if (p.t < t0) continue;
      lo = Math.min(lo, p.min * plot.scale);
      hi = Math.max(hi, p.max * plot.scale);
    }
  }
  if (!isFinite(lo)) {
    ctx.fillText('no samples in the last 10 s', left + 8, top + 16);
    return;
  }
  if (plot.zero) { lo = Math.min(lo, 0); hi = Math.max(hi, 0); }
  if (plot.floor0) lo = Math.min(lo, 0);
  if (hi - lo < 1e-9) { hi += 1e-3 + Math.abs(hi) * 0.05; lo -= 1e-3 + Math.abs(lo) * 0.05; }
  const pad = (hi - lo) * 0.06;
  lo -= pad; hi += pad;
  const X = (t) => left + ((t - t0) / WINDOW_S) * pw;
  const Y = (v) => top + (1 - (v - lo) / (hi - lo)) * ph;
  // grid and labels
  ctx.strokeStyle = '#e6e9ed';
  ctx.lineWidth = 1;
  const step = niceStep(hi - lo, 4);
  const digits = Math.max(0, -Math.floor(Math.log10(step)));
  ctx.textAlign = 'right';
  ctx.textBaseline = 'middle';
  for (let v = Math.ceil(lo / step) * step; v <= hi; v += step) {
    const y = Math.round(Y(v)) + 0.5;
    ctx.beginPath(); ctx.moveTo(left, y); ctx.lineTo(left + pw, y); ctx.stroke();
    ctx.fillText(v.toFixed(digits), left - 4, y);
  }
  ctx.textAlign = 'center';
  ctx.textBaseline = 'top';
  for (let s = 0; s <= WINDOW_S; s += 2) {
    const x = Math.round(X(t0 + s)) + 0.5;
    ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + ph); ctx.stroke();
    ctx.textAlign = s === WINDOW_S ? 'right' : 'center';
    ctx.fillText(s === WINDOW_S ? 'latest' : '−' + (WINDOW_S - s) + ' s', x, top + ph + 3);
  }
  ctx.strokeStyle = '#c3c9d0';
  ctx.strokeRect(left + 0.5, top + 0.5, pw, ph);
  // each line: its min–max band, then its latest values
  ctx.save();
  ctx.beginPath(); ctx.rect(left, top, pw, ph); ctx.clip();
  for (const [k, color] of plot.lines) {
    const pts = (r.series[k] || []).filter((p) => p.t >= t0 - 1);
    if (!pts.length) continue;
    ctx.globalAlpha = 0.18;
    ctx.fillStyle = color;
    ctx.beginPath();
    pts.forEach((p, i) => (i ? ctx.lineTo(X(p.t), Y(p.max * plot.scale)) : ctx.moveTo(X(p.t), Y(p.max * plot.scale))));
    for (let i = pts.length - 1; i >= 0; i--) ctx.lineTo(X(pts[i].t), Y(pts[i].min * plot.scale));
    ctx.closePath();
    ctx.fill();
    ctx.globalAlpha = 1;
    ctx.strokeStyle = color;
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    pts.forEach((p, i) => (i ? ctx.lineTo(X(p.t), Y(p.v * plot.scale)) : ctx.moveTo(X(p.t), Y(p.v * plot.scale))));
    ctx.stroke();
  }
  ctx.restore();
  // legend
  ctx.textAlign = 'left';
  ctx.textBaseline = 'top';
  let lx = left + 8;
  for (const [, color, label] of plot.lines) {
    ctx.fillStyle = color;
    ctx.fillRect(lx, top + 7, 12, 3);
    ctx.fillStyle = '#1d232b';
    ctx.fillText(label, lx + 16, top + 3);
    lx += 24 + ctx.measureText(label).width;
  }
}

let dirty = true;
function frame() {
  if (dirty) {
    dirty = false;
    const r = ehps.rig === null ? null : rigs.get(ehps.rig);
    for (const plot of PLOTS) drawPlot(plot, r);
  }
  requestAnimationFrame(frame);
}

// --- wiring --------------------------------------------------------------------------------

$('rig').addEventListener('change', (e) => selectRig(e.target.value));
window.addEventListener('resize', () => (dirty = true));

function connect() {
  const source = new EventSource('/events');
  source.onopen = () => {
    ehps.connected = true;
    $('connection').textContent = 'live';
  };
  source.onerror = () => {
    ehps.connected = false;
    if (source.readyState === EventSource.CLOSED) {
      // refused (a status other than 200, such as 503 when every event stream slot is taken):
      // the browser does not retry that by itself, as it does a dropped connection
      $('connection').textContent = 'refused; retrying in 5 s…';
      setTimeout(connect, 5000);
    } else {
      $('connection').textContent = 'reconnecting…';
    }
  };
  source.onmessage = (e) => {
    ehps.messages++;
    const m = JSON.parse(e.data);
    if (m.type === 'rigs') onRigs(m.rigs);
    else if (m.type === 'update') onUpdate(m);
  };
}

connect();
requestAnimationFrame(frame);
