// The sphere graph in the map frame, seen from above (x east / right, y north / up, metres), with
// a level of detail that keeps a map of any size fluid:
//   spheres   the view holds at most SPHERE_BUDGET spheres: every sphere and edge of its tiles
//             (fetched tile by tile, cached by tile revision), tiles outlined;
//   tiles     at most TILE_BUDGET tiles: the tiles, shaded by sphere count;
//   overview  coarser: grid cells of the server's overview, shaded by count.
// Positions are drawn relative to the map's centre (float32 stays precise on large maps).
import * as THREE from 'three';
import { Api, SPHERE_BUDGET, mapBox } from './api.js';

const TILE_BUDGET = 6000;
const KEEP_SPHERES = 120000;  // cached tile graphs beyond the view are dropped above this
const EDGE_COLOURS = { 1: [0.42, 0.56, 0.72], 2: [1.0, 0.31, 0.85], 3: [0.31, 0.86, 0.48] };
const SPHERE_COLOUR = [0.6, 0.82, 1.0];
// Drawing order, back to front (the view has no depth buffer).
const LAYER_ORDER = { heat: 0, graticule: 1, tiles: 2, edges: 3, changed: 4, spheres: 5, selected: 10 };
const CHANGED_COLOUR = [1.0, 0.6, 0.18];

function niceStep(x) {
  const p = Math.pow(10, Math.floor(Math.log10(x)));
  for (const m of [1, 2, 5, 10]) if (m * p >= x) return m * p;
  return 10 * p;
}

function heat(t) {
  // dark blue -> cyan -> yellow
  const c = new THREE.Color();
  c.setHSL(0.62 - 0.5 * t, 0.8, 0.25 + 0.35 * t);
  return c;
}

export class MapView {
  constructor(container, labels, hooks) {
    this.container = container;
    this.labels = labels;
    this.hooks = hooks;  // onSelect(node), onLod(text), onFirstPaint()
    // A flat view: no depth or stencil buffer (layers are ordered by renderOrder), no MSAA.
    this.renderer = new THREE.WebGLRenderer({ antialias: false, depth: false, stencil: false });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.renderer.setClearColor(0x10141a);
    container.prepend(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.camera = new THREE.OrthographicCamera(-1, 1, 1, -1, -1e6, 1e6);
    this.camera.position.set(0, 0, 1000);
    this.centre = new THREE.Vector2(0, 0);  // view centre, map frame
    this.mpp = 1;                            // metres per CSS pixel
    this.origin = new THREE.Vector3();       // drawn = map - origin
    this.generation = 0;
    this.graphs = new Map();  // "tx,ty" -> {revision, nodes, edges}
    this.tiles = [];
    this.diffSince = null;
    this.changedTiles = new Set();
    this.selected = null;
    this.nodes = [];  // drawn nodes, for picking
    // lastRefreshMs: from a view change's refresh starting to its drawing (the LOD's requests
    // included); renderMs: the last frame's draw call.
    this.stats = { drawnSpheres: 0, drawnEdges: 0, lod: '', firstPaintMs: null, tilesLoaded: 0, refreshes: 0,
                   lastRefreshMs: null, renderMs: null };
    this.layers = {};
    this.vehicles = new THREE.Group();
    this.scene.add(this.vehicles);
    this.geoLines = [];
    this.initEvents();
    this.resize();
    new ResizeObserver(() => this.resize()).observe(container);
    // The graph's two shader programs (points, lines: both with vertex colours) compiled now, in
    // parallel where the driver can (KHR_parallel_shader_compile), while the graph is on its way.
    const warm = new THREE.Scene();
    const dummy = new THREE.BufferGeometry();
    dummy.setAttribute('position', new THREE.Float32BufferAttribute([0, 0, 0, 1, 1, 0], 3));
    dummy.setAttribute('color', new THREE.Float32BufferAttribute([1, 1, 1, 1, 1, 1], 3));
    warm.add(new THREE.Points(dummy, new THREE.PointsMaterial({ size: 6, sizeAttenuation: false, vertexColors: true })));
    warm.add(new THREE.LineSegments(dummy, new THREE.LineBasicMaterial({ vertexColors: true })));
    this.warming = this.renderer.compileAsync ? this.renderer.compileAsync(warm, this.camera).catch(() => {}) : null;
  }

  // `prefetched`: {graph, tiles} promises of the whole map (boot asked for them already).
  setMap(api, info, prefetched) {
    this.prefetched = prefetched || null;
    this.api = api;
    this.info = info;
    this.generation++;
    this.graphs.clear();
    this.tiles = [];
    this.selected = null;
    this.diffSince = null;
    this.changedTiles.clear();
    this.stats.firstPaintMs = null;
    for (const k of Object.keys(this.layers)) this.setLayer(k, null);
    if (info.bounds) {
      const [x0, y0, z0] = info.bounds.min;
      const [x1, y1, z1] = info.bounds.max;
      this.origin.set((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2);
      this.fit(x0, y0, x1, y1);
    } else {
      this.origin.set(0, 0, 0);
      this.fit(-50, -50, 50, 50);
    }
    this.refresh();
  }

  fit(x0, y0, x1, y1) {
    const w = this.container.clientWidth || 800;
    const h = this.container.clientHeight || 600;
    this.centre.set((x0 + x1) / 2, (y0 + y1) / 2);
    this.mpp = Math.max((x1 - x0 + 10) / w, (y1 - y0 + 10) / h, 0.01) * 1.08;
    this.updateCamera();
  }

  resize() {
    const w = this.container.clientWidth || 1;
    const h = this.container.clientHeight || 1;
    if (this.size && this.size[0] === w && this.size[1] === h) return;
    const first = !this.size;
    this.size = [w, h];
    this.renderer.setSize(w, h);
    this.updateCamera();
    if (!first) this.scheduleRefresh();
  }

  updateCamera() {
    const w = this.container.clientWidth || 1;
    const h = this.container.clientHeight || 1;
    const cx = this.centre.x - this.origin.x;
    const cy = this.centre.y - this.origin.y;
    this.camera.left = cx - (w / 2) * this.mpp;
    this.camera.right = cx + (w / 2) * this.mpp;
    this.camera.top = cy + (h / 2) * this.mpp;
    this.camera.bottom = cy - (h / 2) * this.mpp;
    this.camera.updateProjectionMatrix();
    for (const m of this.vehicles.children) m.scale.setScalar(this.mpp * 14);
    if (this.layers.selected) this.layers.selected.scale.setScalar(this.mpp * 9);
    this.render();
  }

  // The map-frame box the view shows (with a margin).
  viewBox(margin = 0.1) {
    const w = this.container.clientWidth || 1;
    const h = this.container.clientHeight || 1;
    const hw = (w / 2) * this.mpp * (1 + margin);
    const hh = (h / 2) * this.mpp * (1 + margin);
    return { x0: this.centre.x - hw, y0: this.centre.y - hh, x1: this.centre.x + hw, y1: this.centre.y + hh };
  }

  toMap(clientX, clientY) {
    const r = this.container.getBoundingClientRect();
    return new THREE.Vector2(this.centre.x + (clientX - r.left - r.width / 2) * this.mpp,
                             this.centre.y - (clientY - r.top - r.height / 2) * this.mpp);
  }

  toScreen(x, y) {
    const w = this.container.clientWidth;
    const h = this.container.clientHeight;
    return [(x - this.centre.x) / this.mpp + w / 2, h / 2 - (y - this.centre.y) / this.mpp];
  }

  initEvents() {
    const el = this.container;
    let drag = null;
    el.addEventListener('pointerdown', (e) => {
      drag = { x: e.clientX, y: e.clientY, c: this.centre.clone(), moved: false };
      el.setPointerCapture(e.pointerId);
    });
    el.addEventListener('pointermove', (e) => {
      if (!drag) return;
      const dx = e.clientX - drag.x;
      const dy = e.clientY - drag.y;
      if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
      if (drag.moved) {
        this.centre.set(drag.c.x - dx * this.mpp, drag.c.y + dy * this.mpp);
        this.updateCamera();
        this.scheduleRefresh();
      }
    });
    el.addEventListener('pointerup', (e) => {
      const d = drag;
      drag = null;
      if (d && !d.moved) this.click(e.clientX, e.clientY);
    });
    el.addEventListener('wheel', (e) => {
      e.preventDefault();
      const before = this.toMap(e.clientX, e.clientY);
      this.mpp = Math.min(Math.max(this.mpp * Math.pow(1.0015, e.deltaY), 0.002), 5000);
      const after = this.toMap(e.clientX, e.clientY);
      this.centre.add(before.sub(after));
      this.updateCamera();
      this.scheduleRefresh();
    }, { passive: false });
  }

  click(clientX, clientY) {
    const p = this.toMap(clientX, clientY);
    if (this.stats.lod !== 'spheres') {
      // Coarser levels: zoom in where clicked.
      this.centre.copy(p);
      this.mpp /= 4;
      this.updateCamera();
      this.scheduleRefresh();
      return;
    }
    let best = null;
    let bestD = (12 * this.mpp) ** 2;
    for (const n of this.nodes) {
      const d = (n[1] - p.x) ** 2 + (n[2] - p.y) ** 2;
      if (d < bestD) { bestD = d; best = n; }
    }
    if (best) this.select(best);
  }

  select(node) {
    this.selected = node;
    if (!this.layers.selected) {
      const ring = new THREE.Mesh(new THREE.RingGeometry(0.7, 1.0, 24), new THREE.MeshBasicMaterial({ color: 0xffffff }));
      this.setLayer('selected', ring);
    }
    this.layers.selected.position.set(node[1] - this.origin.x, node[2] - this.origin.y, 5);
    this.layers.selected.scale.setScalar(this.mpp * 9);
    this.render();
    this.hooks.onSelect(node);
  }

  // Screen position of a sphere (for the browser test: it clicks there).
  screenOf(id) {
    const n = this.nodes.find((m) => m[0] === id);
    if (!n) return null;
    const r = this.container.getBoundingClientRect();
    const [x, y] = this.toScreen(n[1], n[2]);
    return { x: r.left + x, y: r.top + y };
  }

  setLayer(name, obj) {
    if (obj && name in LAYER_ORDER) obj.renderOrder = LAYER_ORDER[name];
    const old = this.layers[name];
    if (old) {
      this.scene.remove(old);
      old.geometry?.dispose();
      old.material?.dispose();
    }
    if (obj) this.scene.add(obj);
    this.layers[name] = obj || null;
  }

  scheduleRefresh() {
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.refresh(), 120);
  }

  async refresh() {
    if (!this.api || !this.info) return;
    const gen = ++this.generation;
    const started = performance.now();
    const box = this.viewBox();
    const q = Api.box(box);
    const name = encodeURIComponent(this.info.name);
    try {
      // A map within the sphere budget needs no overview: its tiles and graph at once.
      const small = this.info.spheres <= SPHERE_BUDGET;
      const pre = this.prefetched;
      this.prefetched = null;
      const whole = pre ? pre.graph
                  : small && this.graphs.size === 0 ? this.api.json(`/api/maps/${name}/graph?box=${Api.box(mapBox(this.info))}`) : null;
      const ov = small ? { spheres: this.info.spheres, tiles: this.info.tiles }
                       : await this.api.json(`/api/maps/${name}/overview?box=${q}`);
      if (gen !== this.generation) return;
      if (ov.spheres <= SPHERE_BUDGET) {
        const t = await (pre ? pre.tiles : this.api.json(`/api/maps/${name}/tiles?box=${q}`));
        if (gen !== this.generation) return;
        this.tiles = t.tiles;
        this.setLod('spheres', `${t.spheres} spheres in view`);
        this.drawTiles(false);
        this.setLayer('heat', null);
        if (whole) {
          const g = await whole;
          performance.mark('spheremap-graph-received');
          this.splitIntoTiles(g);
        }
        else await this.loadGraphs(gen, name);
        if (gen !== this.generation) return;
        this.drawGraph();
      } else if (ov.tiles <= TILE_BUDGET) {
        const t = await this.api.json(`/api/maps/${name}/tiles?box=${q}`);
        if (gen !== this.generation) return;
        this.tiles = t.tiles;
        this.setLod('tiles', `${t.spheres} spheres in ${t.tiles.length} tiles: zoom in for spheres`);
        this.clearGraph();
        this.drawTiles(true);
      } else {
        this.tiles = [];
        this.setLod('overview', `${ov.spheres} spheres in ${ov.tiles} tiles (cells of ${ov.cell} m): zoom in`);
        this.clearGraph();
        this.setLayer('tiles', null);
        this.drawCells(ov.cells.map((c) => [c[0], c[1], ov.cell, c[2]]));
      }
      if (this.info.origin) this.loadGraticule(gen, name, q);
      this.render();
      this.stats.lastRefreshMs = performance.now() - started;
      this.stats.refreshes++;
      if (this.stats.firstPaintMs === null) {
        this.stats.firstPaintMs = performance.now();
        performance.mark('spheremap-first-paint');
        this.hooks.onFirstPaint?.();
      }
    } catch (e) {
      this.stats.errors = (this.stats.errors || 0) + 1;
      this.stats.lastError = String(e.message || e);
      this.hooks.onError?.(e);
    }
  }

  setLod(lod, text) {
    this.stats.lod = lod;
    this.hooks.onLod?.(lod, text);
  }

  // A graph answer over many tiles into the per-tile cache (an edge goes with its `from` sphere's tile).
  splitIntoTiles(g) {
    const ts = this.info.tile_size;
    const revs = new Map(this.tiles.map((t) => [`${t.tx},${t.ty}`, t]));
    const tileOf = new Map();
    const parts = new Map();
    const part = (k) => {
      if (!parts.has(k)) parts.set(k, { nodes: [], edges: [] });
      return parts.get(k);
    };
    for (const n of g.nodes) {
      const k = `${Math.floor(n[1] / ts)},${Math.floor(n[2] / ts)}`;
      tileOf.set(n[0], k);
      part(k).nodes.push(n);
    }
    for (const e of g.edges) part(tileOf.get(e[1]) || tileOf.get(e[2]) || 'none').edges.push(e);
    for (const [k, p] of parts) {
      const t = revs.get(k);
      this.graphs.set(k, { revision: t ? t.revision : -1, nodes: p.nodes, edges: p.edges, tile: t });
    }
    this.stats.tilesLoaded = this.graphs.size;
  }

  async loadGraphs(gen, name) {
    const wanted = this.tiles.filter((t) => {
      const g = this.graphs.get(`${t.tx},${t.ty}`);
      return !g || g.revision !== t.revision;
    });
    let next = 0;
    const worker = async () => {
      while (next < wanted.length && gen === this.generation) {
        const t = wanted[next++];
        const box = { x0: t.x0, y0: t.y0, x1: t.x0 + t.size, y1: t.y0 + t.size };
        const g = await this.api.json(`/api/maps/${name}/graph?box=${Api.box(box)}`);
        this.graphs.set(`${t.tx},${t.ty}`, { revision: t.revision, nodes: g.nodes, edges: g.edges, tile: t });
      }
    };
    await Promise.all(Array.from({ length: 6 }, worker));
    // Bounded memory: tiles out of view go first.
    let total = 0;
    for (const g of this.graphs.values()) total += g.nodes.length;
    if (total > KEEP_SPHERES) {
      const inView = new Set(this.tiles.map((t) => `${t.tx},${t.ty}`));
      for (const [k, g] of this.graphs) {
        if (total <= KEEP_SPHERES) break;
        if (!inView.has(k)) { total -= g.nodes.length; this.graphs.delete(k); }
      }
    }
    this.stats.tilesLoaded = this.graphs.size;
  }

  clearGraph() {
    this.setLayer('spheres', null);
    this.setLayer('edges', null);
    this.nodes = [];
    this.stats.drawnSpheres = 0;
    this.stats.drawnEdges = 0;
  }

  drawGraph() {
    const byId = new Map();
    const edges = new Map();
    for (const g of this.graphs.values()) {
      for (const n of g.nodes) byId.set(n[0], n);
      for (const e of g.edges) edges.set(e[0], e);
    }
    const nodes = [...byId.values()];
    const pos = new Float32Array(nodes.length * 3);
    const col = new Float32Array(nodes.length * 3);
    nodes.forEach((n, i) => {
      pos.set([n[1] - this.origin.x, n[2] - this.origin.y, 1], i * 3);
      const changed = this.diffSince !== null && n[8] > this.diffSince;
      col.set(changed ? CHANGED_COLOUR : SPHERE_COLOUR, i * 3);
    });
    const geo = new THREE.BufferGeometry();
    geo.setAttribute('position', new THREE.BufferAttribute(pos, 3));
    geo.setAttribute('color', new THREE.BufferAttribute(col, 3));
    const points = new THREE.Points(geo, new THREE.PointsMaterial({ size: 6, sizeAttenuation: false, vertexColors: true }));
    this.setLayer('spheres', points);
    const epos = [];
    const ecol = [];
    let drawnEdges = 0;
    for (const e of edges.values()) {
      const a = byId.get(e[1]);
      const b = byId.get(e[2]);
      if (!a || !b) continue;
      const z = e[3] === 1 ? 0 : 0.5;  // loop closures above odometry
      epos.push(a[1] - this.origin.x, a[2] - this.origin.y, z, b[1] - this.origin.x, b[2] - this.origin.y, z);
      const c = EDGE_COLOURS[e[3]] || EDGE_COLOURS[1];
      ecol.push(...c, ...c);
      drawnEdges++;
    }
    const eg = new THREE.BufferGeometry();
    eg.setAttribute('position', new THREE.Float32BufferAttribute(epos, 3));
    eg.setAttribute('color', new THREE.Float32BufferAttribute(ecol, 3));
    this.setLayer('edges', new THREE.LineSegments(eg, new THREE.LineBasicMaterial({ vertexColors: true })));
    this.nodes = nodes;
    this.stats.drawnSpheres = nodes.length;
    this.stats.drawnEdges = drawnEdges;
    this.render();
  }

  drawTiles(shaded) {
    const pos = [];
    const hi = [];
    for (const t of this.tiles) {
      const x0 = t.x0 - this.origin.x;
      const y0 = t.y0 - this.origin.y;
      const x1 = x0 + t.size;
      const y1 = y0 + t.size;
      const seg = [x0, y0, -1, x1, y0, -1, x1, y0, -1, x1, y1, -1, x1, y1, -1, x0, y1, -1, x0, y1, -1, x0, y0, -1];
      (this.changedTiles.has(`${t.tx},${t.ty}`) ? hi : pos).push(...seg);
    }
    // Vertex colours, as the edges: one line shader program for all lines (first paint compiles less).
    const lines = (p, rgb, z) => {
      const g = new THREE.BufferGeometry();
      g.setAttribute('position', new THREE.Float32BufferAttribute(p.map((v, i) => (i % 3 === 2 ? z : v)), 3));
      const c = new Float32Array(p.length);
      for (let i = 0; i < c.length; i += 3) c.set(rgb, i);
      g.setAttribute('color', new THREE.BufferAttribute(c, 3));
      return new THREE.LineSegments(g, new THREE.LineBasicMaterial({ vertexColors: true }));
    };
    this.setLayer('tiles', lines(pos, [0.255, 0.337, 0.435], -1));
    this.setLayer('changed', lines(hi, CHANGED_COLOUR, 2));
    if (shaded) this.drawCells(this.tiles.map((t) => [t.x0, t.y0, t.size, t.spheres]));
  }

  drawCells(cells) {
    if (!cells.length) { this.setLayer('heat', null); return; }
    const max = Math.max(...cells.map((c) => c[3]));
    const mesh = new THREE.InstancedMesh(new THREE.PlaneGeometry(1, 1), new THREE.MeshBasicMaterial(), cells.length);
    const m = new THREE.Matrix4();
    cells.forEach(([x0, y0, size, n], i) => {
      m.makeScale(size * 0.96, size * 0.96, 1);
      m.setPosition(x0 + size / 2 - this.origin.x, y0 + size / 2 - this.origin.y, -2);
      mesh.setMatrixAt(i, m);
      mesh.setColorAt(i, heat(Math.sqrt(n / max)));
    });
    this.setLayer('heat', mesh);
  }

  // Map-diff: spheres and tiles written after `since` (null: none) highlighted.
  setDiff(since, tiles) {
    this.diffSince = since;
    this.changedTiles = new Set((tiles || []).map((t) => `${t.tx},${t.ty}`));
    if (this.stats.lod === 'spheres') this.drawGraph();
    this.drawTiles(this.stats.lod === 'tiles');
    this.render();
  }

  // Tiles changed by a new revision: their graphs are re-read.
  invalidate(tiles) {
    for (const t of tiles) this.graphs.delete(`${t.tx},${t.ty}`);
    this.scheduleRefresh();
  }

  async loadGraticule(gen, name, q) {
    try {
      const g = await this.api.json(`/api/maps/${name}/graticule?box=${q}`);
      if (gen !== this.generation) return;
      const pos = [];
      const lines = [];
      for (const [kind, list] of [['lat', g.lat], ['lon', g.lon]]) {
        for (const l of list) {
          for (let i = 0; i + 1 < l.points.length; i++) {
            const [ax, ay] = l.points[i];
            const [bx, by] = l.points[i + 1];
            pos.push(ax - this.origin.x, ay - this.origin.y, -1.5, bx - this.origin.x, by - this.origin.y, -1.5);
          }
          lines.push({ kind, deg: l.deg, points: l.points, step: g.step_deg });
        }
      }
      const geo = new THREE.BufferGeometry();
      geo.setAttribute('position', new THREE.Float32BufferAttribute(pos, 3));
      const gc = new Float32Array(pos.length);
      for (let i = 0; i < gc.length; i += 3) gc.set([0.184, 0.353, 0.212], i);
      geo.setAttribute('color', new THREE.BufferAttribute(gc, 3));
      this.setLayer('graticule', new THREE.LineSegments(geo, new THREE.LineBasicMaterial({ vertexColors: true })));
      this.geoLines = lines;
      this.render();
    } catch (e) {
      this.geoLines = [];
    }
  }

  setVehicles(list) {
    while (this.vehicles.children.length > list.length) this.vehicles.remove(this.vehicles.children[this.vehicles.children.length - 1]);
    while (this.vehicles.children.length < list.length) {
      const shape = new THREE.Shape();
      shape.moveTo(1, 0);
      shape.lineTo(-0.6, 0.55);
      shape.lineTo(-0.3, 0);
      shape.lineTo(-0.6, -0.55);
      shape.closePath();
      const m = new THREE.Mesh(new THREE.ShapeGeometry(shape), new THREE.MeshBasicMaterial({ color: 0x4fdc7a }));
      m.renderOrder = 20;
      this.vehicles.add(m);
    }
    list.forEach((v, i) => {
      const m = this.vehicles.children[i];
      if (!v.position) { m.visible = false; return; }
      m.visible = true;
      m.position.set(v.position[0] - this.origin.x, v.position[1] - this.origin.y, 8);
      // Heading: the camera's forward axis (+z of T_world_camera) in the map's x-y plane.
      const q = new THREE.Quaternion(v.rotation[0], v.rotation[1], v.rotation[2], v.rotation[3]);
      const f = new THREE.Vector3(0, 0, 1).applyQuaternion(q);
      m.rotation.set(0, 0, Math.atan2(f.y, f.x));
      m.scale.setScalar(this.mpp * 14);
    });
    this.render();
  }

  render() {
    const t0 = performance.now();
    this.renderer.render(this.scene, this.camera);
    this.drawLabels();
    this.stats.renderMs = performance.now() - t0;
  }

  // Axes in metres (map frame) along the bottom and left edges, WGS84 labels, the scale bar.
  drawLabels() {
    const w = this.container.clientWidth;
    const h = this.container.clientHeight;
    const step = niceStep(this.mpp * 110);
    const b = this.viewBox(0);
    const parts = [];
    const fmt = (v) => (Math.abs(step) >= 1 ? v.toFixed(0) : v.toFixed(2));
    for (let x = Math.ceil(b.x0 / step) * step; x <= b.x1; x += step) {
      const [sx] = this.toScreen(x, 0);
      parts.push(`<span style="left:${sx.toFixed(0)}px;bottom:2px">${fmt(x)} m</span>`);
    }
    for (let y = Math.ceil(b.y0 / step) * step; y <= b.y1; y += step) {
      const [, sy] = this.toScreen(0, y);
      parts.push(`<span style="left:2px;top:${sy.toFixed(0)}px">${fmt(y)} m</span>`);
    }
    for (const l of this.geoLines) {
      // Labelled where the line enters the view's right (latitudes) or top (longitudes) edge.
      let best = null;
      for (const [x, y] of l.points) {
        const [sx, sy] = this.toScreen(x, y);
        if (sx < 0 || sy < 0 || sx > w || sy > h) continue;
        const key = l.kind === 'lat' ? sx : -sy;
        if (!best || key > best.key) best = { key, sx, sy };
      }
      if (!best) continue;
      const digits = Math.max(0, Math.ceil(-Math.log10(l.step)));
      const text = l.kind === 'lat' ? `${Math.abs(l.deg).toFixed(digits)}°${l.deg >= 0 ? 'N' : 'S'}`
                                    : `${Math.abs(l.deg).toFixed(digits)}°${l.deg >= 0 ? 'E' : 'W'}`;
      const x = Math.min(best.sx, w - 70);
      const y = Math.max(best.sy, 12);
      parts.push(`<span class="geo" style="left:${x.toFixed(0)}px;top:${y.toFixed(0)}px">${text}</span>`);
    }
    this.labels.innerHTML = parts.join('');
    const bar = document.getElementById('scalebar');
    const text = document.getElementById('scaletext');
    if (bar && text) {
      const len = niceStep(this.mpp * 100);
      bar.style.width = `${(len / this.mpp).toFixed(0)}px`;
      text.textContent = len >= 1000 ? `${len / 1000} km` : `${len} m`;
    }
  }
}
