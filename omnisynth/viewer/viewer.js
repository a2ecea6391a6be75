// omnisynth view: the page's behaviour. Reads the data embedded in index.html (#viewer-data),
// shows one frame at a time; no library, nothing fetched (the page works from file://).
(function () {
  "use strict";
  var SVG = "http://www.w3.org/2000/svg";
  var data = JSON.parse(document.getElementById("viewer-data").textContent);
  var frames = data.frames;
  var current = -1;
  var shown = { truth: true };
  data.calibrations.forEach(function (c) { shown[c.name] = true; });

  function el(id) { return document.getElementById(id); }

  function svg(tag, attrs, parent) {
    var node = document.createElementNS(SVG, tag);
    Object.keys(attrs).forEach(function (k) { node.setAttribute(k, attrs[k]); });
    if (parent) { parent.appendChild(node); }
    return node;
  }

  function html(tag, text, parent, cls) {
    var node = document.createElement(tag);
    if (text !== undefined && text !== null) { node.textContent = text; }
    if (cls) { node.className = cls; }
    if (parent) { parent.appendChild(node); }
    return node;
  }

  function num(v, digits) {
    return v === null || v === undefined ? "-" : Number(v).toPrecision(digits || 4);
  }

  // One target's truth corners: a line through consecutive visible corners (the target's
  // order), a dot per visible corner, a ring and the id at the first visible one.
  function drawTruth(layer, target, colour) {
    var g = svg("g", { "class": "target-truth", "data-target": target.id }, layer);
    var run = [];
    function flush() {
      if (run.length > 1) {
        svg("polyline", { "class": "order", points: run.join(" "), stroke: colour }, g);
      }
      run = [];
    }
    var first = null;
    target.corners.forEach(function (c, k) {
      if (c === null) { flush(); return; }
      var x = c[0] + 0.5, y = c[1] + 0.5;  // OpenCV pixel centres -> SVG image coordinates
      run.push(x.toFixed(2) + "," + y.toFixed(2));
      svg("circle", { "class": "corner truth", cx: x, cy: y, r: 2.6, fill: colour }, g);
      if (first === null) { first = { x: x, y: y, id: target.ids ? target.ids[k] : k }; }
    });
    flush();
    if (first !== null) {
      svg("circle", { "class": "first", cx: first.x, cy: first.y, r: 7, stroke: colour }, g);
      var label = svg("text", { "class": "first-label", x: first.x + 9, y: first.y - 8,
        fill: colour }, g);
      label.textContent = String(first.id);
    }
  }

  function drawReprojected(layer, name, corners, colour) {
    var g = svg("g", { "class": "target-reprojected", "data-calibration": name }, layer);
    var d = [];
    corners.forEach(function (c) {
      if (c === null) { return; }
      var x = c[0] + 0.5, y = c[1] + 0.5, s = 3.2;
      d.push("M" + (x - s) + " " + (y - s) + "L" + (x + s) + " " + (y + s) +
             "M" + (x - s) + " " + (y + s) + "L" + (x + s) + " " + (y - s));
    });
    svg("path", { d: d.join(""), stroke: colour, "class": "cross" }, g);
  }

  function drawOverlay(frame) {
    var overlay = el("overlay");
    while (overlay.firstChild) { overlay.removeChild(overlay.firstChild); }
    var truth = 0, reproj = 0;
    data.calibrations.forEach(function (cal) {
      if (!shown[cal.name]) { return; }
      var per = frame.reprojected[cal.name] || {};
      Object.keys(per).forEach(function (tid) {
        drawReprojected(overlay, cal.name, per[tid].corners, cal.colour);
        reproj += per[tid].corners.filter(function (c) { return c !== null; }).length;
      });
    });
    if (shown.truth) {
      frame.targets.forEach(function (t, k) {
        drawTruth(overlay, t, data.truth_colours[k % data.truth_colours.length]);
        truth += t.valid;
      });
    }
    overlay.setAttribute("data-truth-corners", String(truth));
    overlay.setAttribute("data-reprojected-corners", String(reproj));
    var total = frame.targets.reduce(function (a, t) { return a + t.valid; }, 0);
    el("overlay-summary").textContent = shown.truth
      ? truth + " truth corners drawn (every valid corner of " + frame.targets.length +
        " target" + (frame.targets.length === 1 ? "" : "s") + ")" +
        (reproj ? "; " + reproj + " reprojected corners" : "")
      : "truth corners hidden (" + total + " valid)";
  }

  function table(parent, head, rows) {
    var t = html("table", null, parent, "grid");
    var tr = html("tr", null, t);
    head.forEach(function (h) { html("th", h, tr); });
    rows.forEach(function (r) {
      var row = html("tr", null, t);
      r.forEach(function (v) { html("td", v, row); });
    });
    return t;
  }

  function drawInfo(frame) {
    var box = el("frame-info");
    while (box.firstChild) { box.removeChild(box.firstChild); }
    html("h2", "Frame " + frame.id, box);
    var c = frame.centre;
    html("p", "camera centre (world): " + c.map(function (v) { return v.toFixed(3); })
      .join(", ") + " m", box);
    if (frame.timestamp_ns !== null && frame.timestamp_ns !== undefined) {
      html("p", "timestamp: " + (frame.timestamp_ns / 1e9).toFixed(6) + " s", box);
    }
    html("p", "rays hitting a surface: " + (100 * frame.hit_share).toFixed(1) +
      " % of the image circle; distance " + (frame.distance_m
        ? num(frame.distance_m[0]) + " to " + num(frame.distance_m[1]) + " m" : "none"), box);
    if (frame.targets.length) {
      html("h3", "Targets", box);
      table(box, ["target", "type", "valid corners"], frame.targets.map(function (t) {
        return [t.id, t.type, t.valid + " / " + t.total];
      }));
    } else {
      html("p", "no target in this frame", box);
    }
    var detectors = Object.keys(frame.detection);
    if (detectors.length) {
      html("h3", "Detection (report.json: distance of the detected corners from the truth)",
        box);
      var rows = [];
      detectors.forEach(function (d) {
        Object.keys(frame.detection[d]).forEach(function (tid) {
          var s = frame.detection[d][tid];
          rows.push([d, tid, s.found ? "yes" : "no", num(s.error_mean_px, 3),
            num(s.error_max_px, 3)]);
        });
      });
      table(box, ["detector", "target", "found", "mean px", "max px"], rows);
    }
    var cals = Object.keys(frame.reprojected);
    if (cals.length) {
      html("h3", "Reprojected corners: offset from the truth", box);
      var r2 = [];
      cals.forEach(function (n) {
        Object.keys(frame.reprojected[n]).forEach(function (tid) {
          var s = frame.reprojected[n][tid];
          r2.push([n, tid, num(s.offset_mean_px, 3), num(s.offset_max_px, 3)]);
        });
      });
      table(box, ["calibration", "target", "mean px", "max px"], r2);
    }
  }

  function show(k) {
    k = Math.max(0, Math.min(frames.length - 1, k));
    var frame = frames[k];
    current = k;
    el("frame-image").src = frame.image;
    ["distance", "normal", "valid"].forEach(function (name) {
      el("layer-" + name).src = frame.layers[name];
    });
    el("frame-index").textContent = "frame " + (k + 1) + " / " + frames.length;
    el("frame-id").textContent = frame.id;
    el("prev").disabled = k === 0;
    el("next").disabled = k === frames.length - 1;
    drawOverlay(frame);
    drawInfo(frame);
    Array.prototype.forEach.call(document.querySelectorAll("#strip .thumb"), function (t) {
      var on = Number(t.getAttribute("data-frame")) === k;
      t.classList.toggle("selected", on);
      if (on && t.scrollIntoView) { t.scrollIntoView({ block: "nearest", inline: "nearest" }); }
    });
    Array.prototype.forEach.call(document.querySelectorAll("svg.trajectory .cam"),
      function (g) {
        var on = Number(g.getAttribute("data-frame")) === k;
        g.classList.toggle("selected", on);
        if (on) { g.parentNode.appendChild(g); }  // drawn last: on top of the others
      });
    document.body.setAttribute("data-frame", String(k));
    if (window.history && window.history.replaceState) {
      try { window.history.replaceState(null, "", "#frame=" + frame.id); } catch (e) { /* */ }
    }
  }

  function buildStrip() {
    var strip = el("strip");
    frames.forEach(function (f, k) {
      var b = html("button", null, strip, "thumb");
      b.type = "button";
      b.setAttribute("data-frame", String(k));
      b.title = "frame " + f.id;
      var img = html("img", null, b);
      img.src = f.thumb;
      img.alt = "frame " + f.id;
      img.loading = "lazy";
      html("span", f.id, b);
      b.addEventListener("click", function () { show(k); });
    });
  }

  function buildToggles() {
    el("toggle-truth").addEventListener("change", function (e) {
      shown.truth = e.target.checked;
      show(current);
    });
    var box = el("calibration-toggles");
    data.calibrations.forEach(function (cal) {
      var label = html("label", null, box);
      var input = html("input", null, label, "toggle-calibration");
      input.type = "checkbox";
      input.checked = true;
      input.setAttribute("data-calibration", cal.name);
      var sw = html("span", null, label, "swatch");
      sw.style.background = cal.colour;
      label.appendChild(document.createTextNode(" " + cal.name + " (reprojected)"));
      input.addEventListener("change", function (e) {
        shown[cal.name] = e.target.checked;
        show(current);
      });
    });
  }

  function start() {
    el("frame-count").textContent = String(frames.length);
    buildStrip();
    buildToggles();
    el("prev").addEventListener("click", function () { show(current - 1); });
    el("next").addEventListener("click", function () { show(current + 1); });
    document.addEventListener("keydown", function (e) {
      if (e.target && e.target.tagName === "INPUT" && e.target.type !== "checkbox") { return; }
      var step = { ArrowRight: 1, ArrowDown: 1, ArrowLeft: -1, ArrowUp: -1, PageDown: 10,
        PageUp: -10 }[e.key];
      if (step !== undefined) { show(current + step); e.preventDefault(); }
      else if (e.key === "Home") { show(0); e.preventDefault(); }
      else if (e.key === "End") { show(frames.length - 1); e.preventDefault(); }
    });
    Array.prototype.forEach.call(document.querySelectorAll("svg.trajectory .cam"),
      function (g) {
        g.addEventListener("click", function () { show(Number(g.getAttribute("data-frame"))); });
      });
    var m = /frame=([^&]+)/.exec(window.location.hash);
    var k = 0;
    if (m) {
      frames.forEach(function (f, j) { if (f.id === decodeURIComponent(m[1])) { k = j; } });
    }
    if (frames.length) { show(k); }
    document.body.setAttribute("data-ready", "true");
  }

  start();
}());
