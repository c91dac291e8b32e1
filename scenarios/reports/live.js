// The live report page (docs/live_page.md; the data from rvm1.scenarios.reports.live): the
// closed loop of `rvm1 run` compiled to WebAssembly, run in the page with the gains,
// parameter set, payload and move set on it. Units: SI inside, degrees and millimetres
// only on the plots. The reference is made here: the closed-form inverse kinematics of
// rvm1.kinematics (project = False) and the quintic of rvm1.scenarios.references, in the
// same operations (tests/test_live_page.py compares the samples with rvm1's).
async function rvm1Live(R, report, hooks) {
const L = JSON.parse(document.getElementById('rvm1-live-data').textContent);
const byId = id => document.getElementById(id);
const status = byId('live-status');
const packed = atob(byId('rvm1-wasm').textContent);
const bytes = new Uint8Array(packed.length);
for (let i = 0; i < packed.length; i++) bytes[i] = packed.charCodeAt(i);
const W = (await WebAssembly.instantiate(bytes, {})).instance.exports;
W._initialize();
const PI = Math.PI, N = 5;

// ---------------------------------------------------------------- kinematics (rvm1.kinematics)
const wrap = x => { let m = (x + PI) % (2 * PI); if (m < 0) m += 2 * PI; return m - PI; };
function rotationFromRpy(r, p, y) {
  const cr = Math.cos(r), sr = Math.sin(r), cp = Math.cos(p), sp = Math.sin(p), cy = Math.cos(y), sy = Math.sin(y);
  return [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
          [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
          [-sp, cp * sr, cp * cr]];
}
const matmul = (A, B) => A.map((row, i) => [0, 1, 2].map(j => A[i][0] * B[0][j] + A[i][1] * B[1][j] + A[i][2] * B[2][j]));
const transpose = A => [0, 1, 2].map(i => [0, 1, 2].map(j => A[j][i]));
function inverse(geo, pose, elbow, what) {
  const tol = 1e-9, p = pose.position.map(Number);
  const R0 = rotationFromRpy(...pose.rpy_deg.map(d => Number(d) * (PI / 180)));
  const a = [R0[0][2], R0[1][2], R0[2][2]];
  if (!p.every(Number.isFinite)) throw new Error(what + ': the position must be 3 finite numbers [m]');
  const phi = Math.hypot(p[0], p[1]) > tol ? Math.atan2(p[1], p[0])
            : Math.hypot(a[0], a[1]) > tol ? Math.atan2(a[1], a[0]) : 0.0;
  const cphi = Math.cos(phi), sphi = Math.sin(phi);
  const off = -sphi * a[0] + cphi * a[1] + 0.0 * a[2];
  if (Math.abs(off) > tol) throw new Error(what + ': orientation not reachable by a 5-axis arm');
  const t234 = Math.atan2(cphi * a[0] + sphi * a[1], -a[2]);
  const lz = geo.S5 + geo.p_z, w = [0, 1, 2].map(i => p[i] - lz * a[i]);
  const r = cphi * w[0] + sphi * w[1], zw = w[2], a23 = geo.a23, a34 = geo.a34;
  let c3 = (r * r + zw * zw - a23 * a23 - a34 * a34) / (2 * a23 * a34);
  if (Math.abs(c3) > 1 + tol)
    throw new Error(what + ': out of reach (the wrist centre is ' + Math.hypot(r, zw).toFixed(4) +
                    ' m from the shoulder, the arm reaches ' + Math.abs(a23 - a34).toFixed(4) + ' to ' + (a23 + a34).toFixed(4) + ' m)');
  c3 = Math.max(-1.0, Math.min(1.0, c3));
  const s3abs = Math.sqrt(Math.max(0.0, 1.0 - c3 * c3)), s3 = elbow === 'up' ? -s3abs : s3abs;
  const t3 = Math.atan2(s3, c3), t2 = Math.atan2(zw, r) - Math.atan2(a34 * s3, a23 + a34 * c3);
  const t4 = t234 - t2 - t3, t = t2 + t3 + t4;
  const c = cphi, s = sphi, c4 = Math.cos(t), s4 = Math.sin(t);
  const R4 = [[c * c4, -c * s4, s], [s * c4, -s * s4, -c], [s4, c4, 0.0]];
  const Rz5 = matmul(transpose(matmul(R4, [[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])), R0);
  return [phi, t2, t3, t4, Math.atan2(Rz5[1][0], Rz5[0][0])].map(wrap);
}
// The tool point (tool_position_closed_form) and the replay's polyline (arm_points).
function toolPoint(geo, q) {
  const lz = geo.S5 + geo.p_z, t23 = q[1] + q[2], t234 = q[1] + q[2] + q[3];
  const reach = geo.a23 * Math.cos(q[1]) + geo.a34 * Math.cos(t23) + lz * Math.sin(t234);
  const z = geo.a23 * Math.sin(q[1]) + geo.a34 * Math.sin(t23) - lz * Math.cos(t234);
  return [Math.cos(q[0]) * reach, Math.sin(q[0]) * reach, z];
}
function armPoints(geo, q) {
  const c1 = Math.cos(q[0]), s1 = Math.sin(q[0]), t234 = q[1] + q[2] + q[3];
  const z5 = [c1 * Math.sin(t234), s1 * Math.sin(t234), -Math.cos(t234)];
  const r3 = geo.a23 * Math.cos(q[1]), r4 = r3 + geo.a34 * Math.cos(q[1] + q[2]);
  const o3 = [c1 * r3, s1 * r3, geo.a23 * Math.sin(q[1])];
  const o4 = [c1 * r4, s1 * r4, o3[2] + geo.a34 * Math.sin(q[1] + q[2])];
  const o5 = o4.map((x, i) => x + geo.S5 * z5[i]), tool = o5.map((x, i) => x + geo.p_z * z5[i]);
  const pts = [[0, 0, -L.waist_column], [0, 0, 0], o3, o4, o5, tool];
  return [0, 1, 2].map(k => pts.map(pt => Math.round(pt[k] * 1e4) / 1e4));
}

// ---------------------------------------------------------------- reference (references.py)
function quinticReference(geo, run, setup) {
  const n = Math.round(setup.duration / run.step), h = run.step, cols = 3 * N;
  const qi = inverse(geo, run.initial, run.elbow, 'initial pose');
  const qfRaw = inverse(geo, setup.final, run.elbow, 'final pose');
  const qf = qi.map((x, j) => x + wrap(qfRaw[j] - x)), dq = qf.map((x, j) => x - qi[j]);
  const ref = new Float64Array((n + 1) * cols), T = setup.move_time;
  for (let k = 0; k <= n; k++) {
    const tau = Math.min(Math.max((h * k - run.start) / T, 0.0), 1.0), inside = tau > 0 && tau < 1;
    const s = tau ** 3 * (10 - 15 * tau + 6 * (tau * tau));
    const ds = inside ? 30 * (tau * tau) * ((1 - tau) * (1 - tau)) / T : 0.0;
    const dds = inside ? 60 * tau * (1 - tau) * (1 - 2 * tau) / (T * T) : 0.0;
    for (let j = 0; j < N; j++) {
      ref[k * cols + j] = qi[j] + s * dq[j];
      ref[k * cols + N + j] = ds * dq[j];
      ref[k * cols + 2 * N + j] = dds * dq[j];
    }
  }
  return {n, h, ref, qi, qf, dq};
}

// ---------------------------------------------------------------- the loop in WebAssembly
function heap(kind, ptr, n) { return new kind(W.memory.buffer, ptr, n); }   // views die when memory grows
function run(setup) {
  const base = L.runs[setup.run], vr = L.vr, started = performance.now();
  const values = L.sets[setup.set].slice();
  values[vr.m_payload] = setup.payload;
  values[vr.h_max] = base.h_max;
  const geo = {a23: values[vr.a23], a34: values[vr.a34], S5: values[vr.S5], p_z: values[vr.p_z]};
  const R1 = quinticReference(geo, base, setup), n = R1.n, cols = 3 * N;
  const q0 = base.q0 || R1.qi;
  for (let j = 0; j < N; j++) { values[vr.q0[j]] = q0[j]; values[vr.qd0[j]] = 0.0; }
  const ctrl = base.controller, nv = values.length;
  // A law that takes the plant's G takes its model's G once the plant is another set (as
  // rvm1 run sets the controller up: gravity from the plant only for the same set).
  const modelValues = ctrl.model_set === null ? values : L.sets[ctrl.model_set];
  const plantValues = L.sets[setup.set].slice();
  plantValues[vr.m_payload] = setup.payload;
  let gravity = ctrl.gravity, usesModel = ctrl.uses_model;
  if (gravity === L.gravity_sources.input && !plantValues.every((x, i) => x === modelValues[i])) {
    gravity = L.gravity_sources.model;
    usesModel = true;
  }
  const lay = W.malloc(5 * 4);
  W.rvm1_web_layout(lay);
  const [nOut, qCol, , pCol] = heap(Int32Array, lay, 5);
  const bytes = {loop: W.rvm1_loop_size(), plant: W.rvm1_web_plant_size(), model: W.rvm1_params_size(),
                 values: 8 * nv, modelValues: 8 * nv, gains: 8 * ctrl.vector.length, ref: 8 * R1.ref.length,
                 Y: 8 * (n + 1) * nOut, TAU: 8 * (n + 1) * N, stop: 4 * 3, err: 8, rc: 4, msg: 1024};
  const P = {};
  for (const k in bytes) P[k] = W.malloc(bytes[k]);
  const text = () => new TextDecoder().decode(heap(Uint8Array, P.msg, 1024)).split('\0')[0];
  try {
    heap(Float64Array, P.values, nv).set(values);
    heap(Float64Array, P.gains, ctrl.vector.length).set(setup.gains);
    heap(Float64Array, P.ref, R1.ref.length).set(R1.ref);
    if (W.rvm1_web_set_plant(P.loop, P.plant, P.values, P.msg, 1024) !== 0) throw new Error('plant: ' + text());
    let model = 0;
    if (usesModel) {
      heap(Float64Array, P.modelValues, nv).set(modelValues);
      if (W.rvm1_params_init(P.model, P.modelValues, P.msg, 1024) !== 0) throw new Error('controller model: ' + text());
      model = P.model;
    }
    if (W.rvm1_loop_set_gains(P.loop, ctrl.law, P.gains, ctrl.vector.length, ctrl.integral, gravity,
                              model, R1.h) !== 0) throw new Error('controller: refused by the C law');
    const t0 = performance.now();
    const rc = W.rvm1_loop_run(P.loop, P.ref, n, 0, n + 1, L.block, R1.h, base.divergence_limit, nOut,
                               P.Y, P.TAU, P.stop, P.err, P.rc, P.msg, 1024);
    const loopSeconds = (performance.now() - t0) / 1000;
    if (rc === -2) throw new Error(text());
    const stop = heap(Int32Array, P.stop, 3);
    const K = rc === 0 ? n + 1 : (rc === -1 ? stop[2] : stop[0] + 1);
    const Y = heap(Float64Array, P.Y, (n + 1) * nOut), TAU = heap(Float64Array, P.TAU, (n + 1) * N);
    const out = {time: new Float64Array(K), q: new Float64Array(K * N), q_ref: new Float64Array(K * N),
                 e: new Float64Array(K * N), p: new Float64Array(K * 3), e_p: new Float64Array(K * 3),
                 tau: new Float64Array(K * N), K, rc, geo, h: R1.h, qf: R1.qf, dq: R1.dq, loopSeconds,
                 note: rc === 0 ? '' : (rc === -1 ? 'the plant failed: ' + text() : 'diverged at t = ' + (stop[0] * R1.h).toFixed(4) + ' s, joint ' + (stop[1] + 1))};
    for (let k = 0; k < K; k++) {
      out.time[k] = R1.h * k;
      const qr = [];
      for (let j = 0; j < N; j++) {
        const q = Y[k * nOut + qCol + j], r = R1.ref[k * cols + j];
        out.q[k * N + j] = q; out.q_ref[k * N + j] = r; out.e[k * N + j] = r - q; out.tau[k * N + j] = TAU[k * N + j];
        qr.push(r);
      }
      const pr = toolPoint(geo, qr);
      for (let i = 0; i < 3; i++) { out.p[k * 3 + i] = Y[k * nOut + pCol + i]; out.e_p[k * 3 + i] = pr[i] - Y[k * nOut + pCol + i]; }
    }
    out.metrics = metrics(out, base);
    out.seconds = (performance.now() - started) / 1000;
    return out;
  } finally {
    for (const k in P) W.free(P[k]);
    W.free(lay);
  }
}

// The summary's metrics (rvm1.scenarios.metrics.metrics_from_arrays).
function metrics(o, base) {
  const K = o.K;
  let sum = 0, max = 0, d2 = 0, dmax = 0, last = -1;
  for (let k = 0; k < K * N; k++) { sum += o.e[k] * o.e[k]; max = Math.max(max, Math.abs(o.e[k])); }
  const dist = k => Math.sqrt(o.e_p[3 * k] * o.e_p[3 * k] + o.e_p[3 * k + 1] * o.e_p[3 * k + 1] + o.e_p[3 * k + 2] * o.e_p[3 * k + 2]);   // np.linalg.norm
  for (let k = 0; k < K; k++) { const d = dist(k); d2 += d * d; dmax = Math.max(dmax, d); }
  let final = 0;
  for (let j = 0; j < N; j++) final = Math.max(final, Math.abs(o.e[(K - 1) * N + j]));
  const band = o.dq.map(x => Math.max(base.settle_fraction * Math.abs(x), base.settle_floor));
  const outside = k => band.some((b, j) => Math.abs(o.q[k * N + j] - o.qf[j]) > b);
  for (let k = 0; k < K; k++) if (outside(k)) last = k;
  let settling = NaN;
  if (o.rc === 0 && last !== K - 1) settling = Math.max(0, (last >= 0 ? o.time[last + 1] : o.time[0]) - base.start);
  return {rms_joint_error: Math.sqrt(sum / (K * N)), max_joint_error: max, final_joint_error: final,
          rms_tool_error: Math.sqrt(d2 / K), max_tool_error: dmax, final_tool_error: dist(K - 1), settling_time: settling};
}

// ---------------------------------------------------------------- the plots and the arm
const LIVE = 'page run', LIVE_REF = 'page reference', LIVE_COLOUR = '#111111';
const SERIES = {fig10: [['q', N, 180 / PI, LIVE, 'solid'], ['q_ref', N, 180 / PI, LIVE_REF, 'dot']],
                fig12: [['e', N, 180 / PI, LIVE, 'solid']], fig13: [['e_p', 3, 1e3, LIVE, 'solid']]};
function redraw(o) {
  const stride = Math.max(1, Math.ceil(o.K / 600));
  for (const id of Object.keys(R.plots)) {
    const gd = byId(id), traces = gd.data.filter(t => t.name !== LIVE && t.name !== LIVE_REF);
    for (const [key, cols, scale, name, dash] of SERIES[id] || []) {
      for (let i = 0; i < cols; i++) {
        const x = [], y = [];
        for (let k = 0; k < o.K; k += stride) { x.push(o.time[k]); y.push(o[key][k * cols + i] * scale); }
        const ax = i ? String(i + 1) : '';
        traces.push({type: 'scatter', mode: 'lines', name, legendgroup: name, showlegend: i === 0, x, y,
                     line: {color: LIVE_COLOUR, dash, width: 1.5}, xaxis: 'x' + ax, yaxis: 'y' + ax,
                     visible: report.hidden.has(name) ? 'legendonly' : true});
      }
    }
    Plotly.react(gd, traces, gd.layout);
  }
  let j = R.arm.lines.findIndex(line => line.name === LIVE);
  if (j < 0) {
    R.arm.lines.push({name: LIVE, text: LIVE, colour: LIVE_COLOUR, width: 2, opacity: 1});
    j = R.arm.lines.length - 1;
    hooks.addLegend(R.arm.lines[j]);
  }
  R.frames[j] = R.times.map(t => {
    const k = Math.min(o.K - 1, Math.round(t / o.h));
    return armPoints(o.geo, Array.from(o.q.subarray(k * N, k * N + N)));
  });
  hooks.drawArm();
}

// ---------------------------------------------------------------- the controls
const form = byId('live-form'), runSel = byId('live-run'), setSel = byId('live-set');
L.runs.forEach((r, i) => runSel.add(new Option(r.name, i)));
Object.keys(L.sets).forEach(k => setSel.add(new Option(k, k)));
const num = id => { const v = Number(byId(id).value); if (!Number.isFinite(v) || byId(id).value.trim() === '') throw new Error(byId(id).title + ': expected a number'); return v; };
function field(id, label, value) {
  const input = document.createElement('input');
  Object.assign(input, {id, type: 'number', step: 'any', value: String(value), title: label});
  const wrapLabel = document.createElement('label');
  wrapLabel.append(label + ' ', input);
  return wrapLabel;
}
function fill() {
  const r = L.runs[+runSel.value], gains = byId('live-gains');
  setSel.value = r.plant_set;
  byId('live-payload').value = String(L.sets[r.plant_set][L.vr.m_payload]);
  r.final.position.forEach((x, i) => { byId('live-end-' + i).value = String(x); });
  byId('live-move').value = String(r.move_time);
  gains.textContent = '';
  for (const g of r.controller.gains.filter(g => g.editable)) {
    const row = document.createElement('div');
    row.append(g.name + ' [' + g.unit + ']: ');
    for (let j = 0; j < g.n; j++) row.append(field('live-' + g.name + '-' + (j + 1), g.name + ' ' + (j + 1), r.controller.vector[g.offset + j]));
    gains.appendChild(row);
  }
}
setSel.addEventListener('change', () => { byId('live-payload').value = String(L.sets[setSel.value][L.vr.m_payload]); });
runSel.addEventListener('change', fill);
fill();
function setup() {
  const r = L.runs[+runSel.value], gains = r.controller.vector.slice();
  for (const g of r.controller.gains.filter(g => g.editable))
    for (let j = 0; j < g.n; j++) gains[g.offset + j] = num('live-' + g.name + '-' + (j + 1));
  const payload = num('live-payload'), move = num('live-move');
  if (!(payload >= 0)) throw new Error('payload mass: expected a number >= 0 kg');
  if (r.controller.designed_on_plant && (setSel.value !== r.plant_set || payload !== L.sets[r.plant_set][L.vr.m_payload]))
    throw new Error('parameter set and payload: run ' + r.name + "'s gain is designed from its plant's set, " +
                    'which rvm1 run would design again for another plant; the page cannot');
  if (!(move > 0)) throw new Error('move duration: expected a number > 0 s');
  return {run: +runSel.value, set: setSel.value, payload, gains, move_time: move, duration: r.duration,
          final: {position: [0, 1, 2].map(i => num('live-end-' + i)), rpy_deg: r.final.rpy_deg}};
}
const fmt = x => (x === null || x === undefined || Number.isNaN(x)) ? '–' : Number(x.toPrecision(4)).toString();
function table(name, recorded, live) {
  const head = ['run', 'RMS joint err [mrad]', 'max joint err [mrad]', 'final joint err [mrad]', 'RMS tool err [mm]',
                'max tool err [mm]', 'final tool err [mm]', 'settling [s]'];
  const keys = ['rms_joint_error', 'max_joint_error', 'final_joint_error', 'rms_tool_error', 'max_tool_error', 'final_tool_error'];
  const row = (label, m) => [label, ...keys.map(k => fmt(m[k] === null ? null : m[k] * 1e3)), fmt(m.settling_time)];
  const t = byId('live-table');
  t.textContent = '';
  for (const cells of [head, row(name + ' (recorded)', recorded || {}), row('page run', live)]) {
    const tr = t.insertRow();
    for (const c of cells) { const td = document.createElement(cells === head ? 'th' : 'td'); td.textContent = c; tr.appendChild(td); }
  }
}
const live = {run: null, last: null, reference: quinticReference, inverse};
live.run = function () {
  let o;
  try { o = run(setup()); } catch (err) { status.textContent = String(err.message || err); live.error = String(err.message || err); return null; }
  live.error = null;
  live.last = o;
  table(L.runs[+runSel.value].name, L.recorded[L.runs[+runSel.value].name], o.metrics);
  redraw(o);
  status.textContent = 'ran ' + (o.K - 1) + ' steps in ' + (o.seconds * 1000).toFixed(0) + ' ms' + (o.note ? '; ' + o.note : '');
  live.runs = (live.runs || 0) + 1;
  return o;
};
byId('live-go').addEventListener('click', live.run);
form.addEventListener('submit', ev => { ev.preventDefault(); live.run(); });
report.live = live;
// A short run first: V8 runs new WebAssembly code unoptimised and compiles the functions
// that turn out hot again, optimised; so the first press is not the slow one.
try { run(Object.assign(setup(), {duration: 0.2})); } catch (err) { /* the press will say */ }
status.textContent = 'ready';
}
