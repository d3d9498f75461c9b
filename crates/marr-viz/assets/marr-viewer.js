// marr's interactive 3D viewer (written by hand; the only dependency is the vendored
// three.js bundle `three-viewer.js`, loaded before this file as the global `THREE`).
//
// Every `<div class="marr-viewer" data-scene="ID">` on the page is filled with the scene
// `window.MARR_SCENES[ID]`, which a `<script src="ID.js">` data file set (fetch() and ES
// modules are blocked over file://, so data travels as classic scripts with base64 arrays).
// Scene schema (written by marr-viz's `viewer` module):
//   { title, budget, shown, total, triangles, frame: "optical" | "z_up", links: [{href, text}],
//     origin: [x, y, z] (metres; positions are stored relative to it),
//     layers: [{ name, kind: "points" | "triangles" | "lines", visible, shown, total,
//                positions: b64 Float32 xyz (metres), labels?: b64 Uint32 (per point or per
//                triangle), colorings: [{ name, colors?: b64 Uint8 rgb, uniform?: [r,g,b],
//                legend: null | {type: "categorical", entries: [[r,g,b,name]]}
//                              | {type: "ramp", stops: [[r,g,b]], min, max, unit} }] }] }
// After every viewer drew its first frame (finished on the GPU, before the load event) the
// page root gets `data-rendered` (the number of viewers) and `data-render-ms` (milliseconds
// since navigation start); errors go to `data-errors` (see the error hook in the page head).
(function () {
  "use strict";

  function decode(b64) {
    var bin = atob(b64);
    var n = bin.length;
    var bytes = new Uint8Array(n);
    for (var i = 0; i < n; i++) bytes[i] = bin.charCodeAt(i);
    return bytes.buffer;
  }

  function el(tag, attrs, text) {
    var e = document.createElement(tag);
    if (attrs) for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    return e;
  }

  function rgbCss(c) {
    return "rgb(" + c[0] + "," + c[1] + "," + c[2] + ")";
  }

  function fmt(v) {
    if (!isFinite(v)) return String(v);
    var a = Math.abs(v);
    if (a !== 0 && (a < 1e-3 || a >= 1e4)) return v.toExponential(3);
    return v.toPrecision(4).replace(/\.?0+$/, "");
  }

  var pending = 0;
  var viewers = 0;

  function frameDone() {
    pending -= 1;
    if (pending === 0) {
      var root = document.documentElement;
      root.setAttribute("data-rendered", String(viewers));
      root.setAttribute("data-render-ms", String(Math.round(performance.now())));
    }
  }

  function Viewer(host, scene) {
    var T = window.THREE;
    host.classList.add("marr-viewer-live");
    var width = host.clientWidth || 800;
    var height = host.clientHeight || 500;
    var renderer = new T.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    renderer.setSize(width, height);
    renderer.setClearColor(0xf4f4f4, 1);
    // marr's colours are sRGB bytes meant as shown: no linear-to-sRGB conversion on output.
    renderer.outputColorSpace = "srgb-linear";
    host.appendChild(renderer.domElement);
    var three = new T.Scene();
    three.add(new T.AmbientLight(0xffffff, 1.2));
    var sun = new T.DirectionalLight(0xffffff, 1.8);
    three.add(sun);

    var box = new T.Box3();
    var objects = [];
    var totalShown = 0;
    scene.layers.forEach(function (layer) {
      var pos = new Float32Array(decode(layer.positions));
      var g = new T.BufferGeometry();
      g.setAttribute("position", new T.BufferAttribute(pos, 3));
      var colorings = layer.colorings.map(function (c) {
        var arr;
        if (c.colors) {
          arr = new Uint8Array(decode(c.colors));
        } else {
          var n = pos.length / 3;
          arr = new Uint8Array(n * 3);
          for (var i = 0; i < n; i++) {
            arr[3 * i] = c.uniform[0];
            arr[3 * i + 1] = c.uniform[1];
            arr[3 * i + 2] = c.uniform[2];
          }
        }
        return { name: c.name, legend: c.legend, attr: new T.BufferAttribute(arr, 3, true) };
      });
      if (colorings.length > 0) g.setAttribute("color", colorings[0].attr);
      var labels = layer.labels ? new Uint32Array(decode(layer.labels)) : null;
      var obj;
      if (layer.kind === "triangles") {
        g.computeVertexNormals();
        obj = new T.Mesh(
          g,
          new T.MeshLambertMaterial({ vertexColors: true, side: T.DoubleSide })
        );
      } else if (layer.kind === "lines") {
        obj = new T.LineSegments(g, new T.LineBasicMaterial({ vertexColors: true }));
      } else {
        obj = new T.Points(
          g,
          new T.PointsMaterial({ vertexColors: true, size: 2, sizeAttenuation: false })
        );
        totalShown += pos.length / 3;
      }
      obj.visible = layer.visible;
      g.computeBoundingBox();
      if (pos.length > 0 && layer.kind !== "lines") box.union(g.boundingBox);
      three.add(obj);
      objects.push({ layer: layer, obj: obj, colorings: colorings, labels: labels, active: 0 });
    });
    if (box.isEmpty()) {
      objects.forEach(function (o) {
        if (o.obj.geometry.boundingBox) box.union(o.obj.geometry.boundingBox);
      });
    }
    if (box.isEmpty()) box.set(new T.Vector3(-1, -1, -1), new T.Vector3(1, 1, 1));
    var centre = box.getCenter(new T.Vector3());
    var radius = Math.max(box.getSize(new T.Vector3()).length() / 2, 1e-6);

    var camera = new T.PerspectiveCamera(40, width / height, radius / 1000, radius * 100);
    var dist = radius / Math.sin((20 * Math.PI) / 180);
    if (scene.frame === "optical") {
      // Sensor convention (x right, y down, z forward): look along +z, y down.
      camera.up.set(0, -1, 0);
      camera.position.set(centre.x, centre.y, centre.z - dist);
    } else {
      camera.up.set(0, 0, 1);
      camera.position.set(centre.x + dist * 0.6, centre.y - dist * 0.7, centre.z + dist * 0.4);
    }
    camera.lookAt(centre);
    var controls = new T.OrbitControls(camera, renderer.domElement);
    controls.target.copy(centre);
    controls.update();

    // Point size in pixels: a few pixels for sparse clouds, 1-2 for dense ones.
    var baseSize = totalShown > 200000 ? 1.5 : totalShown > 20000 ? 2.5 : 4;
    var sizeScale = 1;
    function applySize() {
      objects.forEach(function (o) {
        if (o.obj.isPoints) o.obj.material.size = baseSize * sizeScale * (window.devicePixelRatio || 1);
      });
    }
    applySize();

    function render() {
      sun.position.copy(camera.position).sub(controls.target).normalize();
      renderer.render(three, camera);
    }
    controls.addEventListener("change", render);

    // --- overlays: title, colour-by, layers, point size, legend, pick readout, links
    var panel = el("div", { class: "marr-panel" });
    host.appendChild(panel);
    panel.appendChild(el("div", { class: "marr-title" }, scene.title));
    panel.appendChild(
      el(
        "div",
        { class: "marr-budget" },
        scene.total === 0 && scene.triangles
          ? scene.triangles.toLocaleString() + " triangles shown"
          : scene.shown.toLocaleString() + " of " + scene.total.toLocaleString() + " points" +
            (scene.triangles ? " and " + scene.triangles.toLocaleString() + " triangles" : "") +
            " shown (display budget " + scene.budget.toLocaleString() + " points)"
      )
    );
    var names = [];
    objects.forEach(function (o) {
      o.colorings.forEach(function (c) {
        if (names.indexOf(c.name) < 0) names.push(c.name);
      });
    });
    var select = el("select", { class: "marr-color-by", title: "colour by" });
    select.appendChild(el("option", { value: "" }, "colour by: default"));
    names.forEach(function (n) {
      select.appendChild(el("option", { value: n }, "colour by: " + n));
    });
    panel.appendChild(select);
    var layerBox = el("div", { class: "marr-layers" });
    panel.appendChild(layerBox);
    objects.forEach(function (o) {
      var label = el("label");
      var cb = el("input", { type: "checkbox" });
      cb.checked = o.layer.visible;
      cb.addEventListener("change", function () {
        o.obj.visible = cb.checked;
        updateLegend();
        render();
      });
      label.appendChild(cb);
      var count = o.layer.kind === "points"
        ? " (" + o.layer.shown.toLocaleString() +
          (o.layer.shown < o.layer.total ? " of " + o.layer.total.toLocaleString() : "") + ")"
        : "";
      label.appendChild(document.createTextNode(" " + o.layer.name + count));
      layerBox.appendChild(label);
    });
    var sizeLabel = el("label", { class: "marr-size" }, "point size ");
    var size = el("input", { type: "range", min: "0.25", max: "4", step: "0.25", value: "1" });
    size.addEventListener("input", function () {
      sizeScale = parseFloat(size.value);
      applySize();
      render();
    });
    sizeLabel.appendChild(size);
    panel.appendChild(sizeLabel);
    if (scene.links && scene.links.length) {
      var links = el("div", { class: "marr-links" }, "full data: ");
      scene.links.forEach(function (l, i) {
        if (i > 0) links.appendChild(document.createTextNode(", "));
        links.appendChild(el("a", { href: l.href }, l.text));
      });
      panel.appendChild(links);
    }
    var legend = el("div", { class: "marr-legend" });
    host.appendChild(legend);
    var pick = el("div", { class: "marr-pick" }, "click a point to read it");
    host.appendChild(pick);

    function updateLegend() {
      legend.textContent = "";
      var seen = {};
      objects.forEach(function (o) {
        if (!o.obj.visible || o.colorings.length === 0) return;
        var c = o.colorings[o.active];
        if (!c.legend) return;
        if (c.legend.type === "ramp") {
          var key = "ramp:" + c.name + ":" + c.legend.min + ":" + c.legend.max;
          if (seen[key]) return;
          seen[key] = true;
          var block = el("div", { class: "marr-ramp" });
          block.appendChild(el("div", null, c.name + (c.legend.unit ? " (" + c.legend.unit + ")" : "")));
          var bar = el("div", { class: "marr-bar" });
          bar.style.background = "linear-gradient(to right," + c.legend.stops.map(rgbCss).join(",") + ")";
          block.appendChild(bar);
          var ends = el("div", { class: "marr-ends" });
          ends.appendChild(el("span", null, fmt(c.legend.min)));
          ends.appendChild(el("span", null, fmt(c.legend.max)));
          block.appendChild(ends);
          legend.appendChild(block);
        } else {
          c.legend.entries.forEach(function (e) {
            var key = "cat:" + e.join(",");
            if (seen[key]) return;
            seen[key] = true;
            var row = el("div", { class: "marr-entry" });
            var sw = el("span", { class: "marr-swatch" });
            sw.style.background = rgbCss(e);
            row.appendChild(sw);
            row.appendChild(document.createTextNode(" " + e[3]));
            legend.appendChild(row);
          });
        }
      });
      legend.style.display = legend.childNodes.length ? "block" : "none";
    }

    select.addEventListener("change", function () {
      objects.forEach(function (o) {
        var k = 0;
        for (var i = 0; i < o.colorings.length; i++) if (o.colorings[i].name === select.value) k = i;
        o.active = k;
        if (o.colorings.length) o.obj.geometry.setAttribute("color", o.colorings[k].attr);
      });
      updateLegend();
      render();
    });
    updateLegend();

    // Picking: a click (not a drag) raycasts the visible layers.
    var raycaster = new T.Raycaster();
    var down = null;
    renderer.domElement.addEventListener("pointerdown", function (e) {
      down = [e.clientX, e.clientY];
    });
    renderer.domElement.addEventListener("pointerup", function (e) {
      if (!down || Math.abs(e.clientX - down[0]) + Math.abs(e.clientY - down[1]) > 4) return;
      var r = renderer.domElement.getBoundingClientRect();
      var ndc = new T.Vector2(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
      raycaster.setFromCamera(ndc, camera);
      raycaster.params.Points.threshold = radius / 300;
      var targets = objects.filter(function (o) { return o.obj.visible && !o.obj.isLineSegments; });
      var hits = raycaster.intersectObjects(targets.map(function (o) { return o.obj; }), false);
      if (!hits.length) {
        pick.textContent = "no point under the cursor";
        return;
      }
      var h = hits[0];
      var o = objects.filter(function (x) { return x.obj === h.object; })[0];
      var p = h.object.isPoints
        ? new T.Vector3().fromBufferAttribute(h.object.geometry.attributes.position, h.index)
        : h.point;
      var org = scene.origin || [0, 0, 0];
      var text = o.layer.name + ": (" + fmt(p.x + org[0]) + ", " + fmt(p.y + org[1]) + ", " + fmt(p.z + org[2]) + ") m";
      var idx = h.object.isPoints ? h.index : h.faceIndex;
      if (o.labels && idx !== undefined && idx < o.labels.length) text += ", label " + o.labels[idx];
      pick.textContent = text;
    });

    function resize() {
      var w = host.clientWidth || width;
      var hh = host.clientHeight || height;
      renderer.setSize(w, hh);
      camera.aspect = w / hh;
      camera.updateProjectionMatrix();
      render();
    }
    window.addEventListener("resize", resize);

    render();
    // Wait for the GPU to finish the first frame (reading one pixel back forces it), so
    // `data-rendered` / `data-render-ms` mean "drawn", before the page's load event.
    var gl = renderer.getContext();
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
    host.setAttribute("data-rendered", "1");
    frameDone();
  }

  function initAll() {
    var hosts = document.querySelectorAll(".marr-viewer");
    var scenes = window.MARR_SCENES || {};
    viewers = hosts.length;
    pending = hosts.length;
    if (!window.THREE) throw new Error("marr viewer: three-viewer.js did not load");
    for (var i = 0; i < hosts.length; i++) {
      var id = hosts[i].getAttribute("data-scene");
      if (!scenes[id]) {
        console.error("marr viewer: no data for scene " + id + " (is " + id + ".js beside the page?)");
        continue;
      }
      try {
        new Viewer(hosts[i], scenes[id]);
      } catch (err) {
        console.error("marr viewer: scene " + id + ": " + (err && err.stack ? err.stack : err));
      }
    }
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", initAll);
  else initAll();
})();
