// dbnslam report.html: every plot is built here from the page's JSON block (no network).
// Every string that comes from the data (estimator, dataset and landmark names, notes, reasons)
// reaches the page as text: textContent and setAttribute, never innerHTML; and Plotly, which reads
// a few tags in its labels, gets them with < > & as entities (shown as typed).
const D = JSON.parse(document.getElementById('dbnslam-data').textContent);
function plain(s) {
  return String(s).replace(/&/g, '&amp;').replace(/</g, '&lt;').replace(/>/g, '&gt;');
}
function element(tag, text, attributes) {
  const e = document.createElement(tag);
  if (text !== undefined && text !== null) { e.textContent = text; }
  for (const [k, v] of Object.entries(attributes || {})) { e.setAttribute(k, v); }
  return e;
}

function float64(b64) {
  const bin = atob(b64);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) { bytes[i] = bin.charCodeAt(i); }
  return Array.from(new Float64Array(bytes.buffer));
}
function int8(b64) {
  const bin = atob(b64);
  const out = new Int8Array(bin.length);
  for (let i = 0; i < bin.length; i++) { out[i] = (bin.charCodeAt(i) << 24) >> 24; }
  return out;
}
function columns(encoded) {
  const out = {};
  for (const [name, cols] of Object.entries(encoded)) {
    out[name] = {};
    for (const [c, b64] of Object.entries(cols)) { out[name][c] = float64(b64); }
  }
  return out;
}
const perStep = columns(D.per_step);
const landmarks = columns(D.landmarks);
const names = D.estimators;
const shown = Object.fromEntries(names.map((n) => [n, true]));

document.getElementById('heading').textContent = 'dbnslam report: ' + D.dataset;
document.getElementById('subheading').textContent =
  'Reference of the per-step tables: ' + D.reference + '. Estimators: ' + names.join(', ') + '.';
document.getElementById('verdict-note').textContent = 'The verdict: ' + D.verdict_note + '.';

// ---------------------------------------------------------------- summary table
const summary = D.summary;
const col = (name) => summary.columns.indexOf(name);
function bandClass(row, name) {
  const v = row[col(name)], lo = row[col(name + '_lo')], hi = row[col(name + '_hi')];
  if (v === null || lo === null || hi === null || lo === undefined) { return ''; }
  return v > hi ? 'bad' : (v < lo ? 'low' : 'good');
}
function cellText(v) {
  if (v === null) { return ''; }
  if (typeof v === 'number') { return Number.isInteger(v) ? String(v) : v.toPrecision(4); }
  return String(v);
}
let sortBy = null, ascending = true;
function drawSummary() {
  const table = document.getElementById('summary');
  const rows = summary.rows.filter((r) => shown[r[0]]);
  if (sortBy !== null) {
    rows.sort((a, b) => {
      const x = a[sortBy], y = b[sortBy];
      if (x === y) { return 0; }
      if (x === null) { return 1; }
      if (y === null) { return -1; }
      return (x < y ? -1 : 1) * (ascending ? 1 : -1);
    });
  }
  table.replaceChildren();
  const head = element('thead'), tr = element('tr');
  // shown in summary.csv's order, but the verdict right beside the estimator's name (the
  // frozen first column); its reason is the verdict cell's tooltip
  const verdictAt = summary.columns.indexOf('verdict');
  const order = summary.columns.map((_, i) => i).filter((i) => i !== verdictAt);
  if (verdictAt >= 0) { order.splice(1, 0, verdictAt); }
  order.forEach((i) => {
    const c = summary.columns[i];
    const th = element('th', c + (sortBy === i ? (ascending ? ' \u25b2' : ' \u25bc') : ''),
      { 'data-column': String(i) });
    th.addEventListener('click', () => {
      ascending = sortBy === i ? !ascending : true;
      sortBy = i;
      drawSummary();
    });
    tr.appendChild(th);
  });
  head.appendChild(tr);
  const body = element('tbody');
  for (const r of rows) {
    const row = element('tr', null, { 'data-estimator': String(r[0]) });
    order.forEach((i) => {
      const v = r[i], name = summary.columns[i];
      let cls = '';
      if (name === 'verdict') {
        cls = v === 'consistent' ? 'good' : (v === 'over-confident' ? 'bad' : 'other');
      } else if (summary.columns.includes(name + '_lo')) {
        cls = bandClass(r, name);
      }
      const why = summary.columns.indexOf('verdict_reason');
      const tip = name === 'verdict' && why >= 0 ? r[why] : v;  // a verdict's tooltip: why
      const td = element('td', cellText(v), { title: tip === null ? '' : String(tip) });
      if (cls) { td.className = cls; }
      row.appendChild(td);
    });
    body.appendChild(row);
  }
  table.appendChild(head);
  table.appendChild(body);
  for (const li of document.querySelectorAll('[data-estimator-line]')) {
    li.hidden = !shown[li.getAttribute('data-estimator-line')];
  }
}
const notes = document.getElementById('notes');
for (const [name, line] of Object.entries(D.notes)) {
  notes.appendChild(element('li', name + ': ' + line, { 'data-estimator-line': name }));
}
const verdicts = document.getElementById('verdicts');
const vcol = col('verdict'), rcol = col('verdict_reason');
for (const r of summary.rows) {
  if (vcol < 0) { break; }
  const li = element('li', null, { 'data-estimator-line': String(r[0]) });
  li.appendChild(element('strong', String(r[0])));
  const badge = element('span', ' ' + (r[vcol] === null ? '' : r[vcol]),
    { class: r[vcol] === 'consistent' ? 'good' : (r[vcol] === 'over-confident' ? 'bad' : 'other') });
  li.appendChild(badge);
  if (rcol >= 0 && r[rcol] !== null) { li.appendChild(element('span', ': ' + r[rcol], { class: 'reason' })); }
  verdicts.appendChild(li);
}

// ---------------------------------------------------------------- per-step NEES
const band = D.nees_band;
function neesTraces() {
  const traces = [];
  let first = Infinity, last = -Infinity;
  for (const n of names) {
    const s = perStep[n];
    if (!s) { continue; }
    first = Math.min(first, s.step[0]);
    last = Math.max(last, s.step[s.step.length - 1]);
    traces.push({ x: s.step, y: s.nees.map((v) => (Number.isFinite(v) && v > 0 ? v : null)),
      name: plain(n), meta: n, mode: 'lines', line: { color: D.colors[n], width: 1 } });
  }
  for (const [i, v] of band.entries()) {
    traces.push({ x: [first, last], y: [v, v], mode: 'lines', name: i ? '95 % band' : 'band lo',
      showlegend: i === 1, line: { color: '#444', dash: 'dash', width: 1 }, hoverinfo: 'y' });
  }
  return traces;
}
const anyNees = names.some((n) => perStep[n] && perStep[n].nees.some((v) => Number.isFinite(v)));
if (!anyNees) {
  const plot = document.getElementById('nees-plot');
  plot.parentNode.insertBefore(element('p', 'No pose NEES: the dataset has no ground truth, and ' +
    'a per-step reference covers no estimate here (the summary\'s verdicts say which tests ' +
    'remain).', { class: 'note', id: 'no-nees' }), plot);
}
// a log axis labelled at the powers of ten only, in plain numbers (0.1, 1, 10, 100)
const LOG_AXIS = { type: 'log', dtick: 1, exponentformat: 'none', minor: { ticks: 'outside' } };
Plotly.newPlot('nees-plot', neesTraces(), {
  margin: { t: 10 }, xaxis: { title: { text: 'step' } },
  yaxis: { title: { text: 'pose NEES' }, ...LOG_AXIS }, legend: { orientation: 'h' },
}, { responsive: true });

// ---------------------------------------------------------------- trajectories
const scale = D.ellipse_scale;
function ellipse(cx, cy, a, b, c) {
  // the 95 % ellipse of the 2x2 covariance [[a, b], [b, c]] around (cx, cy)
  const mean = (a + c) / 2, d = Math.sqrt(((a - c) / 2) ** 2 + b * b);
  const l1 = Math.max(mean + d, 0), l2 = Math.max(mean - d, 0);
  const phi = 0.5 * Math.atan2(2 * b, a - c);
  const xs = [], ys = [];
  for (let i = 0; i <= 48; i++) {
    const t = (2 * Math.PI * i) / 48;
    const u = scale * Math.sqrt(l1) * Math.cos(t), v = scale * Math.sqrt(l2) * Math.sin(t);
    xs.push(cx + u * Math.cos(phi) - v * Math.sin(phi));
    ys.push(cy + u * Math.sin(phi) + v * Math.cos(phi));
  }
  return [xs, ys];
}
function landmarkEllipses(lm) {
  const xs = [], ys = [];
  for (let i = 0; i < lm.x.length; i++) {
    const [ex, ey] = ellipse(lm.x[i], lm.y[i], lm.cov_xx[i], lm.cov_xy[i], lm.cov_yy[i]);
    xs.push(...ex, null);
    ys.push(...ey, null);
  }
  return [xs, ys];
}
const rowOfStep = {};
let steps = [];
for (const n of names) {
  const s = perStep[n];
  if (!s) { continue; }
  rowOfStep[n] = new Map(s.step.map((k, i) => [k, i]));
  steps = steps.concat(s.step);
}
steps = Array.from(new Set(steps)).sort((a, b) => a - b);
const trajTraces = [], movingIndex = {};
if (D.truth) {
  trajTraces.push({ x: float64(D.truth.x), y: float64(D.truth.y), name: 'truth', mode: 'lines',
    line: { color: D.truth_color, dash: 'dash', width: 1 } });
  trajTraces.push({ x: float64(D.truth.landmarks_x), y: float64(D.truth.landmarks_y),
    name: 'true landmarks', mode: 'markers', marker: { symbol: 'x', color: D.truth_color, size: 5 } });
}
for (const n of names) {
  const s = perStep[n];
  if (!s) { continue; }
  trajTraces.push({ x: s.x, y: s.y, name: plain(n), meta: n, legendgroup: n, mode: 'lines',
    line: { color: D.colors[n], width: 1.2 } });
  if (landmarks[n]) {
    const [lx, ly] = landmarkEllipses(landmarks[n]);
    trajTraces.push({ x: lx, y: ly, meta: n, legendgroup: n, showlegend: false, mode: 'lines',
      hoverinfo: 'skip', line: { color: D.colors[n], width: 0.8 } });
    trajTraces.push({ x: landmarks[n].x, y: landmarks[n].y, meta: n, legendgroup: n,
      showlegend: false, mode: 'markers', marker: { color: D.colors[n], size: 4 },
      text: landmarks[n].landmark.map((j) => plain('landmark ' + j)), hoverinfo: 'text+x+y' });
  }
  movingIndex[n] = trajTraces.length;
  trajTraces.push({ x: [], y: [], meta: n, legendgroup: n, showlegend: false, mode: 'lines',
    line: { color: D.colors[n], width: 2 }, hoverinfo: 'skip' });
  trajTraces.push({ x: [], y: [], meta: n, legendgroup: n, showlegend: false, mode: 'markers',
    marker: { color: D.colors[n], size: 8, symbol: 'circle-open' } });
}
Plotly.newPlot('trajectory-plot', trajTraces, {
  margin: { t: 10 }, xaxis: { title: { text: 'x [m]' } },
  yaxis: { title: { text: 'y [m]' }, scaleanchor: 'x' }, legend: { orientation: 'h' },
}, { responsive: true });
const slider = document.getElementById('step-slider');
slider.max = Math.max(steps.length - 1, 0);
function showStep(index) {
  const k = steps[index];
  document.getElementById('step-label').textContent = 'step ' + k + ' of ' + steps[steps.length - 1];
  const xs = [], ys = [], idx = [];
  for (const n of names) {
    if (!(n in movingIndex)) { continue; }
    const s = perStep[n], i = rowOfStep[n].get(k);
    let e = [[], []], p = [[], []];
    if (i !== undefined) {
      e = ellipse(s.x[i], s.y[i], s.cov_xx[i], s.cov_xy[i], s.cov_yy[i]);
      p = [[s.x[i]], [s.y[i]]];
    }
    xs.push(e[0], p[0]);
    ys.push(e[1], p[1]);
    idx.push(movingIndex[n], movingIndex[n] + 1);
  }
  Plotly.restyle('trajectory-plot', { x: xs, y: ys }, idx);
}
slider.value = slider.max;
slider.addEventListener('input', () => showStep(Number(slider.value)));
showStep(Number(slider.value));

// ---------------------------------------------------------------- joint correlations
let busy = Promise.resolve();  // the redraw under way (see the estimator switches below)
const choice = document.getElementById('joint-choice');
function fillChoice() {
  const keep = choice.value;
  choice.replaceChildren();
  for (const n of Object.keys(D.joints)) {
    if (shown[n]) { choice.appendChild(element('option', n, { value: n })); }
  }
  if (Object.keys(D.joints).includes(keep) && shown[keep]) { choice.value = keep; }
}
function drawJoint() {
  const j = D.joints[choice.value];
  const plot = document.getElementById('joint-plot');
  if (!j) {
    Plotly.purge(plot);
    plot.textContent = Object.keys(D.joints).length ? 'Every estimate with a final joint is ' +
      'switched off.' : 'No estimate reports its final joint.';
    return Promise.resolve();
  }
  plot.textContent = '';
  const q = int8(j.int8), z = [];
  for (let r = 0; r < j.n; r++) { z.push(Array.from(q.slice(r * j.n, (r + 1) * j.n), (v) => v / 127)); }
  const labels = j.labels.map(plain);
  return Plotly.react('joint-plot', [{ z: z, x: labels, y: labels, type: 'heatmap', zmin: -1, zmax: 1,
    colorscale: 'RdBu', hovertemplate: '%{y} / %{x}: %{z:.3f}<extra></extra>' }],
  { margin: { t: 10 }, yaxis: { autorange: 'reversed', scaleanchor: 'x' } }, { responsive: true });
}
choice.addEventListener('change', () => { busy = busy.then(drawJoint); });
fillChoice();
busy = drawJoint();

// ---------------------------------------------------------------- estimator switches
// Plotly's redraws are asynchronous (automargin): a redraw started before the last one ended
// fails, so the plots are redrawn one after another, and clicks made meanwhile are coalesced
// into one redraw with the state they left.
let queued = false;
function applyShown() {
  queued = false;
  const redraws = [];
  for (const id of ['nees-plot', 'trajectory-plot']) {
    const div = document.getElementById(id), idx = [], vis = [];
    div.data.forEach((t, i) => { if (t.meta in shown) { idx.push(i); vis.push(shown[t.meta]); } });
    if (idx.length) { redraws.push(Plotly.restyle(div, { visible: vis }, idx)); }
  }
  fillChoice();
  redraws.push(drawJoint());
  drawSummary();
  return Promise.all(redraws);
}
function scheduleShown() {
  if (queued) { return; }
  queued = true;
  busy = busy.then(applyShown);
}
const toggles = document.getElementById('toggles');
for (const n of names) {
  const label = element('label', null, { class: 'toggle' });
  const box = element('input', null, { type: 'checkbox', 'data-estimator': n });
  box.checked = true;
  const swatch = element('span', null, { class: 'swatch' });
  swatch.style.background = D.colors[n];
  label.appendChild(box);
  label.appendChild(swatch);
  label.appendChild(document.createTextNode(n));
  box.addEventListener('change', (e) => {
    shown[n] = e.target.checked;
    scheduleShown();
  });
  toggles.appendChild(label);
}
drawSummary();
