// counterfault report: decode the embedded series, draw every figure, follow the zoom.
// Reads <script type="application/json" id="cf-data">; sets body[data-ready] to "1" once
// every figure is drawn ("error" and body[data-error] on a failure).
(function () {
  "use strict";
  var body = document.body;
  function fail(err) {
    body.dataset.ready = "error";
    body.dataset.error = String(err && err.stack ? err.stack : err);
    var note = document.createElement("p");  // for people: the tables above still hold
    note.id = "cf-error";
    note.textContent = "The figures could not be drawn: " + String(err);
    body.insertBefore(note, body.firstChild);
    console.error("counterfault report: " + String(err));
  }
  if (typeof DecompressionStream === "undefined" || typeof Plotly === "undefined") {
    fail("this browser cannot draw the report: it needs DecompressionStream (Chrome 80,"
      + " Firefox 113, Safari 16.4 or later) and the inlined plotly.js");
    return;
  }
  var DATA;
  try {
    DATA = JSON.parse(document.getElementById("cf-data").textContent);
  } catch (err) {
    fail(err);
    return;
  }
  var BUDGET = DATA.point_budget;
  // state per figure id: decoded segments and what each trace shows now (for people and tests)
  var state = {};
  // milliseconds since navigation: report.js starts (plotly.js parsed), every figure drawn
  var timing = { script: performance.now(), drawn: null };
  window.cfReport = { data: DATA, state: state, timing: timing };

  function bytes(b64) {
    var bin = atob(b64);
    var out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }

  // the codes are little-endian int16: a typed-array view of them where the machine is
  // little-endian too (every usual one), else a copy read byte-order-safe
  var LITTLE = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

  function inflate(b64) {
    var stream = new Blob([bytes(b64)]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Response(stream).arrayBuffer().then(function (buf) {
      if (LITTLE) return new Int16Array(buf);  // a view, no copy
      var view = new DataView(buf);
      var n = buf.byteLength / 2;
      var out = new Int16Array(n);
      for (var i = 0; i < n; i++) out[i] = view.getInt16(2 * i, true);
      return out;
    });
  }

  // the segments of one trace; a segment's values are undone from its deltas when first
  // drawn (at the start only the level that shows the whole run is)
  var raw = new WeakMap();  // segment -> its codes, kept out of the state that tests read

  function decode(enc) {
    return inflate(enc.data).then(function (codes) {
      return enc.segments.map(function (seg) {
        var s = { kind: seg.kind, bin: seg.bin, x0: seg.x0, dx: seg.dx, n: seg.n, y: null };
        raw.set(s, { codes: codes, offset: seg.offset, enc: enc });
        return s;
      });
    });
  }

  function values(s) {
    if (s.y !== null) return s.y;
    var r = raw.get(s), enc = r.enc, codes = r.codes, y = new Array(s.n), acc = 0;
    for (var j = 0; j < s.n; j++) {
      var d = codes[r.offset + j];
      acc = j === 0 ? d : ((acc + d) << 16) >> 16;
      y[j] = acc === enc.missing ? null : enc.lo + (acc + 32767) * enc.scale;
    }
    s.y = y;
    return y;
  }

  function extent(segs) {
    var a = Infinity, b = -Infinity;
    segs.forEach(function (s) {
      a = Math.min(a, s.x0);
      b = Math.max(b, s.x0 + (s.n - 1) * s.dx);
    });
    return [a, b];
  }

  // the finest segment that covers [a, b] with at most BUDGET points there
  function pick(segs, a, b) {
    var best = null;
    segs.forEach(function (s) {
      var end = s.x0 + (s.n - 1) * s.dx;
      if (s.kind === "window" && !(s.x0 <= a && end >= b)) return;
      var i0 = Math.max(0, Math.floor((a - s.x0) / s.dx) - 1);
      var i1 = Math.min(s.n, Math.ceil((b - s.x0) / s.dx) + 2);
      if (i1 - i0 <= BUDGET && (best === null || s.bin < best.seg.bin)) {
        best = { seg: s, i0: i0, i1: Math.max(i0, i1) };
      }
    });
    if (best === null) {  // the coarsest level, whole (never more than BUDGET points)
      var c = segs.filter(function (s) { return s.kind === "level"; }).pop();
      best = { seg: c, i0: 0, i1: c.n };
    }
    var s = best.seg, x = new Array(best.i1 - best.i0);
    for (var j = best.i0; j < best.i1; j++) x[j - best.i0] = s.x0 + j * s.dx;
    return { x: x, y: values(s).slice(best.i0, best.i1), bin: s.bin, kind: s.kind };
  }

  function show(fig, gd, range, first) {
    var st = state[fig.id];
    var xs = [], ys = [], shown = [];
    st.decoded.forEach(function (segs) {
      var r = range || extent(segs);
      var p = pick(segs, r[0], r[1]);
      xs.push(p.x);
      ys.push(p.y);
      shown.push({ bin: p.bin, kind: p.kind, points: p.x.length });
    });
    st.shown = shown;
    st.range = range;
    if (first) return { x: xs, y: ys };
    var idx = fig.traces.map(function (_, k) { return k; });
    return Plotly.restyle(gd, { x: xs, y: ys }, idx).then(function () {
      st.updates += 1;
      gd.dataset.updates = String(st.updates);
    });
  }

  function onRelayout(fig, gd, ev) {
    var range = null;
    if (ev["xaxis.range[0]"] !== undefined) {
      range = [Number(ev["xaxis.range[0]"]), Number(ev["xaxis.range[1]"])];
    } else if (Array.isArray(ev["xaxis.range"])) {
      range = [Number(ev["xaxis.range"][0]), Number(ev["xaxis.range"][1])];
    } else if (!ev["xaxis.autorange"]) {
      return;  // a y-only zoom, a resize: the time range is unchanged
    }
    show(fig, gd, range, false).catch(fail);
  }

  function draw(fig) {
    var gd = document.getElementById(fig.id);
    var config = { displaylogo: false, responsive: true };
    if (fig.kind !== "series") {
      return Plotly.newPlot(gd, fig.data, fig.layout, config);
    }
    return Promise.all(fig.traces.map(function (t) { return decode(DATA.series[t.series]); }))
      .then(function (decoded) {
        state[fig.id] = { decoded: decoded, shown: [], range: null, updates: 0 };
        var xy = show(fig, gd, null, true);
        var traces = fig.traces.map(function (t, k) {
          return Object.assign({ x: xy.x[k], y: xy.y[k] }, t.style);
        });
        return Plotly.newPlot(gd, traces, fig.layout, config);
      })
      .then(function () {
        gd.on("plotly_relayout", function (ev) { onRelayout(fig, gd, ev); });
      });
  }

  Promise.all(DATA.figures.map(draw)).then(function () {
    timing.drawn = performance.now();
    body.dataset.ready = "1";
  }, fail);
})();
