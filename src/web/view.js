// mavdock's operator view: one drawing for the live page (server-sent
// events) and the recorded flight (a time slider over embedded tracks).
// Data: {mode, plan: {cell_m, step_s, epsilon_cells, rho_cells, vehicles:
// [{sysid, cells, dock_step, holds, pieces}]}, state: {phase, t_steps,
// seq, min_separation, verdict, vehicles: [{sysid, status, reason, pos,
// alt_rel_m, mode, armed, t_steps, err_cells, max_err_cells, trail,
// events}]}, recording: {t_min, t_max, source, verdict, vehicles: [{sysid,
// track: [[t, x, y]], held_at, held_reason, lost_at, docked_step, status,
// events}]}}. Cells and steps throughout; x east, y north.
(function () {
  'use strict';
  var SVG = 'http://www.w3.org/2000/svg';
  var data = JSON.parse(document.getElementById('mavdock-data').textContent);
  var plan = data.plan || { vehicles: [] };
  var planBySysid = {};
  var extent = 2;
  var drawnPlanKey = null;

  function el(name, attrs, parent) {
    var e = document.createElementNS(SVG, name);
    for (var k in attrs) { e.setAttribute(k, attrs[k]); }
    if (parent) { parent.appendChild(e); }
    return e;
  }
  function clear(node) { while (node.firstChild) { node.removeChild(node.firstChild); } }
  function colour(sysid) { return 'hsl(' + ((sysid * 137.508) % 360).toFixed(1) + ',70%,42%)'; }
  function fmt(x, p) { return (x === null || x === undefined || isNaN(x)) ? '-' : Number(x).toFixed(p); }
  function dist(a, b) { return Math.hypot(a[0] - b[0], a[1] - b[1]); }
  function inTerminal(p) { return Math.abs(p[0]) <= 0.5 && Math.abs(p[1]) <= 0.5; }

  // The spline: cubic Hermite pieces {t0, t1, p0, v0, p1, v1}.
  function splineAt(pieces, t) {
    if (!pieces || !pieces.length) { return null; }
    var first = pieces[0], last = pieces[pieces.length - 1];
    if (t <= first.t0) { return first.p0.slice(); }
    if (t >= last.t1) { return last.p1.slice(); }
    for (var i = 0; i < pieces.length; i++) {
      var q = pieces[i];
      if (t <= q.t1) {
        var h = q.t1 - q.t0;
        if (h <= 0) { return q.p0.slice(); }
        var s = (t - q.t0) / h, s2 = s * s, s3 = s2 * s;
        var a = 2 * s3 - 3 * s2 + 1, b = s3 - 2 * s2 + s, c = -2 * s3 + 3 * s2, d = s3 - s2;
        return [0, 1].map(function (k) {
          return a * q.p0[k] + b * h * q.v0[k] + c * q.p1[k] + d * h * q.v1[k];
        });
      }
    }
    return last.p1.slice();
  }

  function setPlan(p) {
    plan = p || { vehicles: [] };
    planBySysid = {};
    extent = 2;
    plan.vehicles.forEach(function (v) {
      planBySysid[v.sysid] = v;
      v.cells.forEach(function (c) { extent = Math.max(extent, Math.abs(c[0]) + 1, Math.abs(c[1]) + 1); });
    });
  }

  function growExtent(state) {
    var grown = false;
    (state.vehicles || []).forEach(function (v) {
      if (v.pos) {
        var need = Math.ceil(Math.max(Math.abs(v.pos[0]), Math.abs(v.pos[1])) + 1);
        if (need > extent) { extent = need; grown = true; }
      }
    });
    return grown;
  }

  function drawStatic() {
    var map = document.getElementById('map');
    var R = extent;
    map.setAttribute('viewBox', [-R, -R, 2 * R, 2 * R].join(' '));
    document.getElementById('flip').setAttribute('transform', 'scale(1,-1)');
    var grid = document.getElementById('grid');
    clear(grid);
    el('rect', { x: -0.5, y: -0.5, width: 1, height: 1, fill: '#c8e6c9', id: 'terminal' }, grid);
    for (var k = -R + 0.5; k <= R; k += 1) {
      el('line', { x1: k, y1: -R, x2: k, y2: R, stroke: '#e0e0e0', 'stroke-width': 0.02 }, grid);
      el('line', { x1: -R, y1: k, x2: R, y2: k, stroke: '#e0e0e0', 'stroke-width': 0.02 }, grid);
    }
    el('line', { x1: -R, y1: 0, x2: R, y2: 0, stroke: '#b0bec5', 'stroke-width': 0.02 }, grid);
    el('line', { x1: 0, y1: -R, x2: 0, y2: R, stroke: '#b0bec5', 'stroke-width': 0.02 }, grid);
    for (var i = -R + 1; i < R; i += 2) {
      text(grid, i, -R + 0.25, String(i), 0.3, '#90a4ae');
      text(grid, -R + 0.3, i, String(i), 0.3, '#90a4ae');
    }
    var g = document.getElementById('plan');
    clear(g);
    plan.vehicles.forEach(function (v) {
      var col = colour(v.sysid);
      var pg = el('g', { class: 'planned', 'data-sysid': v.sysid }, g);
      v.cells.forEach(function (c, k) {
        if (k === 0 || c[0] !== v.cells[k - 1][0] || c[1] !== v.cells[k - 1][1]) {
          el('rect', { x: c[0] - 0.16, y: c[1] - 0.16, width: 0.32, height: 0.32, fill: col, 'fill-opacity': 0.18, stroke: col, 'stroke-opacity': 0.5, 'stroke-width': 0.015 }, pg);
        }
      });
      if (v.pieces && v.pieces.length) {
        var pts = [];
        v.pieces.forEach(function (q) {
          for (var j = 0; j <= 8; j++) {
            var p = splineAt([q], q.t0 + (q.t1 - q.t0) * j / 8);
            pts.push(p[0].toFixed(3) + ',' + p[1].toFixed(3));
          }
        });
        el('polyline', { points: pts.join(' '), fill: 'none', stroke: col, 'stroke-width': 0.035, 'stroke-dasharray': '0.12 0.08', class: 'spline' }, pg);
      }
    });
  }

  function text(parent, x, y, s, size, fill) {
    // The map is flipped (y north up): flip text back.
    var t = el('text', { x: x, y: -y, transform: 'scale(1,-1)', 'font-size': size, fill: fill, 'text-anchor': 'middle', 'dominant-baseline': 'middle' }, parent);
    t.textContent = s;
    return t;
  }

  function lastEvent(v) {
    if (v.reason) { return v.reason; }
    var ev = v.events || [];
    return ev.length ? ev[ev.length - 1] : '';
  }

  function draw(state) {
    var planKey = JSON.stringify([plan.vehicles.map(function (v) { return v.sysid; }), extent]);
    if (growExtent(state) || planKey !== drawnPlanKey) {
      drawStatic();
      drawnPlanKey = JSON.stringify([plan.vehicles.map(function (v) { return v.sysid; }), extent]);
    }
    var eps = plan.epsilon_cells, rho = plan.rho_cells;
    document.getElementById('phase').textContent = state.phase || '';
    var clock = document.getElementById('clock');
    var horizon = plan.vehicles.reduce(function (m, v) { return Math.max(m, v.dock_step); }, 0);
    if (state.t_steps === null || state.t_steps === undefined) {
      clock.textContent = 't = - steps';
      clock.removeAttribute('data-t');
    } else {
      clock.textContent = 't = ' + fmt(state.t_steps, 2) + ' steps of ' + horizon + ' (' + fmt(state.t_steps * plan.step_s, 1) + ' s)';
      clock.setAttribute('data-t', String(state.t_steps));
    }
    var sep = document.getElementById('separation');
    var ms = state.min_separation;
    if (ms) {
      sep.textContent = 'min separation ' + fmt(ms.cells, 2) + ' cells (' + ms.pair[0] + '\u2013' + ms.pair[1] + '), \u03c1 = ' + rho + ', \u03c1 + 2\u03b5 = ' + fmt(rho + 2 * eps, 2);
      sep.className = 'separation' + (ms.cells <= rho ? ' bad' : ms.cells <= rho + 2 * eps ? ' tight' : '');
      sep.setAttribute('data-cells', String(ms.cells));
    } else {
      sep.textContent = 'min separation -';
      sep.className = 'separation';
      sep.removeAttribute('data-cells');
    }
    document.getElementById('verdict').textContent = state.verdict || '';

    var trails = document.getElementById('trails');
    var targets = document.getElementById('targets');
    var vg = document.getElementById('vehicles');
    clear(trails); clear(targets); clear(vg);
    var tbody = document.querySelector('#fleet tbody');
    clear(tbody);
    (state.vehicles || []).forEach(function (v) {
      var col = colour(v.sysid);
      var pv = planBySysid[v.sysid];
      if (v.trail && v.trail.length > 1) {
        el('polyline', { points: v.trail.map(function (p) { return p[0].toFixed(3) + ',' + p[1].toFixed(3); }).join(' '), fill: 'none', stroke: col, 'stroke-width': 0.06, 'stroke-opacity': 0.85, class: 'trail', 'data-sysid': v.sysid }, trails);
      }
      var t = v.t_steps;
      if (pv && t !== null && t !== undefined && (v.status === 'flying' || v.status === 'starting')) {
        var target = splineAt(pv.pieces, t);
        if (target) {
          el('circle', { cx: target[0], cy: target[1], r: eps, fill: 'none', stroke: col, 'stroke-width': 0.02, 'stroke-dasharray': '0.05 0.04', class: 'target' }, targets);
        }
      }
      if (v.pos) {
        var g = el('g', { class: 'vehicle', id: 'vehicle-' + v.sysid, 'data-sysid': v.sysid, 'data-status': v.status }, vg);
        el('circle', { cx: v.pos[0], cy: v.pos[1], r: 0.16, fill: v.status === 'docked' ? '#9e9e9e' : col, stroke: '#fff', 'stroke-width': 0.03 }, g);
        if (v.status === 'held') {
          el('circle', { cx: v.pos[0], cy: v.pos[1], r: 0.27, fill: 'none', stroke: '#c62828', 'stroke-width': 0.06 }, g);
        } else if (v.status === 'lost') {
          el('circle', { cx: v.pos[0], cy: v.pos[1], r: 0.27, fill: 'none', stroke: '#000', 'stroke-width': 0.05, 'stroke-dasharray': '0.06 0.05' }, g);
        }
        text(g, v.pos[0], v.pos[1] + 0.33, String(v.sysid), 0.26, '#263238');
      }
      var tr = document.createElement('tr');
      tr.setAttribute('data-sysid', v.sysid);
      tr.setAttribute('data-status', v.status);
      var err = v.err_cells;
      var frac = (err === null || err === undefined) ? 0 : err / eps;
      var cells = [
        '<span class="swatch" style="background:' + col + '"></span>' + v.sysid,
        v.status + (v.armed ? '' : (v.mode ? ' (disarmed)' : '')),
        v.mode || '-',
        '<span class="bar' + (frac > 1 ? ' over' : frac > 0.45 ? ' warn' : '') + '"><i style="width:' + Math.min(100, 100 * frac).toFixed(0) + '%"></i></span> ' + fmt(err, 3),
        fmt(v.max_err_cells, 3),
        fmt(v.alt_rel_m, 1),
        pv ? String(pv.dock_step) + (pv.holds ? ' (' + pv.holds + ' held)' : '') : '-',
        lastEvent(v)
      ];
      var classes = ['sysid', 'status', 'mode', 'err', 'maxerr', 'alt', 'dock', 'why'];
      cells.forEach(function (html, k) {
        var td = document.createElement('td');
        td.className = classes[k];
        if (k === 0 || k === 3) { td.innerHTML = html; } else { td.textContent = html; }
        tr.appendChild(td);
      });
      tbody.appendChild(tr);
    });
    document.body.setAttribute('data-vehicles', String((state.vehicles || []).length));
  }

  // ---- recorded flights: the state at plan time t from the tracks.
  var rec = data.recording;
  function eventTime(e) {
    var m = /t = (-?[0-9.]+) steps/.exec(e);
    return m ? parseFloat(m[1]) : null;
  }
  function prepare() {
    rec.vehicles.forEach(function (rv) {
      var pv = planBySysid[rv.sysid];
      var m = 0;
      rv.maxErr = rv.track.map(function (p) {
        if (pv && p[0] >= 0 && !(rv.held_at !== null && p[0] >= rv.held_at) && !(rv.docked_step !== null && p[0] >= rv.docked_step)) {
          var q = splineAt(pv.pieces, p[0]);
          if (q) { m = Math.max(m, dist([p[1], p[2]], q)); }
        }
        return m;
      });
    });
  }
  function frameAt(t) {
    var vehicles = rec.vehicles.map(function (rv) {
      var pts = rv.track, pos = null, trail = [], idx = -1;
      var lo = 0, hi = pts.length - 1;
      if (pts.length && t >= pts[0][0]) {
        while (lo < hi) { var mid = (lo + hi + 1) >> 1; if (pts[mid][0] <= t) { lo = mid; } else { hi = mid - 1; } }
        idx = lo;
        var a = pts[idx], b = pts[Math.min(idx + 1, pts.length - 1)];
        var f = b[0] > a[0] ? Math.min(1, (t - a[0]) / (b[0] - a[0])) : 0;
        pos = [a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])];
        for (var i = 0; i <= idx; i++) { trail.push([pts[i][1], pts[i][2]]); }
        trail.push(pos);
      }
      var status, reason = null;
      var endT = pts.length ? pts[pts.length - 1][0] : -Infinity;
      if (rv.lost_at !== null && t >= rv.lost_at) { status = 'lost'; reason = rv.lost_reason; }
      else if (rv.held_at !== null && t >= rv.held_at) { status = 'held'; reason = rv.held_reason; }
      else if (rv.docked_step !== null && t >= rv.docked_step) { status = 'docked'; }
      else if (t < 0) { status = 'starting'; }
      else if (t >= endT && rv.status) { status = rv.status; }
      else { status = 'flying'; }
      var pv = planBySysid[rv.sysid];
      var err = null;
      if (pv && pos && t >= 0 && status === 'flying') {
        var q = splineAt(pv.pieces, t);
        if (q) { err = dist(pos, q); }
      }
      return {
        sysid: rv.sysid, status: status, reason: reason, pos: pos, alt_rel_m: null, mode: null, armed: true,
        t_steps: t, err_cells: err, max_err_cells: idx >= 0 ? Math.max(rv.maxErr[idx], err || 0) : null, trail: trail,
        events: (rv.events || []).filter(function (e) { var et = eventTime(e); return et === null || et <= t; })
      };
    });
    var best = null;
    var out = vehicles.filter(function (v) { return v.pos && !inTerminal(v.pos); });
    for (var i = 0; i < out.length; i++) {
      for (var j = i + 1; j < out.length; j++) {
        var d = dist(out[i].pos, out[j].pos);
        if (!best || d < best.cells) { best = { cells: d, pair: [out[i].sysid, out[j].sysid] }; }
      }
    }
    return {
      phase: 'recorded (' + rec.source + ')', t_steps: t, min_separation: best,
      verdict: t >= rec.t_max - 1e-6 ? rec.verdict : null, vehicles: vehicles
    };
  }

  function startRecorded() {
    document.body.setAttribute('data-mode', 'recorded');
    prepare();
    var controls = document.getElementById('controls');
    controls.hidden = false;
    var slider = document.getElementById('time');
    var play = document.getElementById('play');
    var speed = document.getElementById('speed');
    slider.min = rec.t_min; slider.max = rec.t_max;
    var m = /t=(-?[0-9.]+|end)/.exec(location.hash);
    var t0 = m ? (m[1] === 'end' ? rec.t_max : parseFloat(m[1])) : rec.t_min;
    slider.value = Math.min(rec.t_max, Math.max(rec.t_min, t0));
    function show() { draw(frameAt(parseFloat(slider.value))); }
    var timer = null, last = 0;
    function tick(now) {
      if (timer === null) { return; }
      var dt = (now - last) / 1000; last = now;
      var t = parseFloat(slider.value) + dt * parseFloat(speed.value);
      if (t >= rec.t_max) { t = rec.t_max; stop(); }
      slider.value = t; show();
      if (timer !== null) { timer = requestAnimationFrame(tick); }
    }
    function stop() { if (timer !== null) { cancelAnimationFrame(timer); } timer = null; play.textContent = 'play'; }
    play.addEventListener('click', function () {
      if (timer !== null) { stop(); return; }
      if (parseFloat(slider.value) >= rec.t_max) { slider.value = rec.t_min; }
      play.textContent = 'pause'; last = performance.now(); timer = requestAnimationFrame(tick);
    });
    slider.addEventListener('input', function () { stop(); show(); });
    window.addEventListener('hashchange', function () {
      var m2 = /t=(-?[0-9.]+|end)/.exec(location.hash);
      if (m2) { slider.value = m2[1] === 'end' ? rec.t_max : parseFloat(m2[1]); show(); }
    });
    show();
  }

  function startLive() {
    document.body.setAttribute('data-mode', 'live');
    var updates = 0;
    var linkEl = document.getElementById('link');
    if (data.state) { draw(data.state); }
    if (!window.EventSource) { linkEl.textContent = 'no EventSource: reload to update'; return; }
    var es = new EventSource('events');
    function onState(state) {
      updates += 1;
      document.body.setAttribute('data-updates', String(updates));
      linkEl.textContent = 'live';
      draw(state);
    }
    es.addEventListener('snapshot', function (e) {
      var s = JSON.parse(e.data);
      setPlan(s.plan);
      drawnPlanKey = null;
      onState(s.state);
    });
    es.addEventListener('state', function (e) { onState(JSON.parse(e.data)); });
    es.onerror = function () { linkEl.textContent = 'disconnected (retrying)'; };
  }

  setPlan(plan);
  document.title = data.title || document.title;
  if (data.mode === 'recorded' && rec) { startRecorded(); } else { startLive(); }
})();
