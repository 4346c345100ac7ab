// The inspector's page: map choice and token, the map view, a sphere's detail, a tile's cloud,
// the change feed and the vehicles. window.__inspector exposes the page's state to the browser
// test (web/app/test/inspector_browser_test.mjs).
import './style.css';
import { Api, ApiError, SPHERE_BUDGET, mapBox } from './api.js';
// three.js (mapview, cloudview) is imported once the first requests are out: this entry is small
// and its fetches leave while the big chunk is still being parsed.
let MapView = null;
let CloudView = null;
const views = import('./mapview.js').then((m) => { MapView = m.MapView; });

const $ = (id) => document.getElementById(id);
const state = { api: null, map: null, info: null, revision: 0, vehicles: [], cloud: null, selected: null, feed: [] };

function tokenFromHash() {
  // #token=... (not sent to the server; removed from the address bar at once).
  const m = location.hash.match(/token=([^&]+)/);
  if (m) {
    sessionStorage.setItem('spheremap-token', decodeURIComponent(m[1]));
    history.replaceState(null, '', location.pathname + location.search);
  }
  return sessionStorage.getItem('spheremap-token') || '';
}

function status(text) {
  $('status').textContent = text || '';
}

function explain(e) {
  if (e instanceof ApiError) {
    if (e.status === 401) return `${e.message}\nEnter a token (spheremap token create --scopes read).`;
    return `${e.code}: ${e.message}`;
  }
  return String(e);
}

const kb = (n) => (n / 1024).toFixed(1);
const mb = (n) => (n / 1048576).toFixed(2);
const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));

let view = null;  // made by loadMaps() once the first requests are out
function makeView() {
  performance.mark('spheremap-view-start');
  view = new MapView($('view'), $('labels'), {
    onSelect: (node) => showSphere(node[0]),
    onLod: (lod, text) => { $('lod').textContent = `${lod}: ${text}`; },
    onError: (e) => status(explain(e)),
  });
  performance.mark('spheremap-view-ready');
}
let cloud = null;  // its WebGL context is made on first use (page start stays fast)

async function openMap(name, listed, prefetched) {
  state.map = name;
  const info = listed || (await state.api.json(`/api/maps/${encodeURIComponent(name)}`));
  await views;
  if (!view) makeView();
  state.info = info;
  state.revision = info.revision;
  state.feed = [];
  $('feed').innerHTML = '';
  $('detail').hidden = true;
  $('cloud').hidden = true;
  const b = info.bounds;
  $('info').innerHTML = `<h2>${esc(info.name)}</h2><table>
    <tr><td>spheres</td><td>${info.spheres.toLocaleString()}</td></tr>
    <tr><td>edges</td><td>${info.edges.toLocaleString()}</td></tr>
    <tr><td>tiles</td><td>${info.tiles.toLocaleString()} of ${info.tile_size} m</td></tr>
    <tr><td>bounds</td><td>${b ? `${b.min.map((v) => v.toFixed(1)).join(', ')}<br>${b.max.map((v) => v.toFixed(1)).join(', ')}` : 'empty'}</td></tr>
    <tr><td>earth</td><td>${info.origin ? `${info.origin.lat_deg.toFixed(6)}, ${info.origin.lon_deg.toFixed(6)} (ENU)` : 'not anchored'}</td></tr>
    <tr><td>uuid</td><td>${esc(info.uuid)}</td></tr>
    <tr><td>created</td><td>${new Date(info.created_unix * 1000).toISOString().slice(0, 19)} by ${esc(info.creator)}</td></tr></table>`;
  $('revision').textContent = `revision ${info.revision}`;
  $('since').max = info.revision;
  view.setMap(state.api, info, prefetched);
}

async function showSphere(id) {
  const name = encodeURIComponent(state.map);
  try {
    const s = await state.api.json(`/api/maps/${name}/spheres/${id}`);
    state.selected = s;
    $('detail').hidden = false;
    $('dtitle').textContent = `Sphere ${s.id}`;
    const q = s.rotation;
    $('dtable').innerHTML = `
      <tr><td>position</td><td>${s.position.map((v) => v.toFixed(3)).join(', ')} m</td></tr>
      <tr><td>rotation</td><td>${q.map((v) => v.toFixed(4)).join(', ')} (x y z w)</td></tr>
      <tr><td>stamp</td><td>${s.stamp.toFixed(3)} s</td></tr>
      <tr><td>camera</td><td>${s.camera.kind} ${s.camera.width}×${s.camera.height}, ${s.levels} levels</td></tr>
      <tr><td>tile</td><td>${s.tile.join(', ')}</td></tr>
      <tr><td>revision</td><td>${s.revision}</td></tr>
      <tr><td>provenance</td><td>${esc(s.provenance)}</td></tr>
      <tr><td>blobs</td><td>${s.blobs.length}, ${kb(s.blob_bytes)} KB</td></tr>`;
    $('blobs').querySelector('tbody').innerHTML = s.blobs
      .map((b) => `<tr><td>${b.channel}</td><td>${b.level}</td><td>${b.codec}</td><td>${kb(b.bytes)}</td></tr>`).join('');
    $('cloudbtn').textContent = `Point cloud of tile ${s.tile.join(', ')}`;
    const has = (c) => s.blobs.some((b) => b.channel === c);
    const load = async (img, path, caption, label) => {
      img.removeAttribute('src');
      img.dataset.loaded = '';
      try {
        const { url, headers } = await state.api.imageUrl(path);
        img.onload = () => { img.dataset.loaded = '1'; };
        img.src = url;
        if (caption) caption(headers);
      } catch (e) {
        img.alt = `${label}: ${explain(e)}`;
      }
    };
    const base = `/api/maps/${name}/spheres/${id}`;
    await Promise.all([
      has('rgb') ? load($('img-rgb'), `${base}/rgb.png`, null, 'rgb') : load($('img-rgb'), `${base}/intensity.png`, null, 'intensity'),
      load($('img-depth'), `${base}/depth.png`, (h) => {
        const r = (h.get('X-Depth-Range') || '').split(',').map(Number);
        $('cap-depth').textContent = r.length === 2 ? `Depth: ${r[0].toFixed(1)} m (red) to ${r[1].toFixed(1)} m (blue); black unknown` : 'Depth';
      }, 'depth'),
      load($('img-saliency'), `${base}/saliency.png?points=20000`, (h) => {
        $('cap-saliency').textContent = `Saliency: the ${Number(h.get('X-Points') || 0).toLocaleString()} most salient pixels (red first)`;
      }, 'saliency'),
    ]);
  } catch (e) {
    status(explain(e));
  }
}

async function showCloud() {
  if (!state.selected) return;
  const [tx, ty] = state.selected.tile;
  const t0 = performance.now();
  $('cloud').hidden = false;
  $('cloudtitle').textContent = `tile ${tx}, ${ty}: loading…`;
  try {
    if (!CloudView) CloudView = (await import('./cloudview.js')).CloudView;
    if (!cloud) cloud = new CloudView($('cloudview'));
    const { buffer } = await state.api.bytes(`/api/maps/${encodeURIComponent(state.map)}/tiles/${tx}/${ty}/cloud.drc`);
    const bytes = buffer.byteLength;  // (the decoder's worker takes the buffer)
    const points = await cloud.show(buffer);
    await new Promise((r) => requestAnimationFrame(() => r()));
    const ms = performance.now() - t0;
    state.cloud = { tx, ty, points, bytes, ms };
    $('cloudtitle').textContent = `tile ${tx}, ${ty}: ${points.toLocaleString()} points, ${kb(bytes)} KB Draco, ${ms.toFixed(0)} ms (tile frame: map minus ${tx * state.info.tile_size}, ${ty * state.info.tile_size}) · drag to orbit`;
  } catch (e) {
    state.cloud = { tx, ty, error: explain(e) };
    $('cloudtitle').textContent = explain(e);
  }
}

async function highlight() {
  const since = Number($('since').value);
  try {
    const ch = await state.api.json(`/api/maps/${encodeURIComponent(state.map)}/changes?since=${since}`);
    view?.setDiff(since, ch.tiles);
    status(`${ch.tiles.length} tile${ch.tiles.length === 1 ? "" : "s"} changed after revision ${since}`);
  } catch (e) {
    status(explain(e));
  }
}

async function pollChanges() {
  if (!state.api || !state.map) return;
  try {
    const ch = await state.api.json(`/api/maps/${encodeURIComponent(state.map)}/changes?since=${state.revision}`);
    if (ch.revision > state.revision) {
      const byRev = new Map();
      for (const t of ch.tiles) byRev.set(t.revision, (byRev.get(t.revision) || 0) + 1);
      for (const [rev, n] of [...byRev].sort((a, b) => a[0] - b[0])) {
        const li = document.createElement('li');
        li.textContent = `revision ${rev}: ${n} tile${n === 1 ? '' : 's'} changed (${new Date().toLocaleTimeString()})`;
        $('feed').prepend(li);
        state.feed.push({ revision: rev, tiles: n });
      }
      state.revision = ch.revision;
      $('revision').textContent = `revision ${ch.revision}`;
      view?.invalidate(ch.tiles);
    }
  } catch (_) { /* shown by the next call that fails */ }
}

async function pollVehicles() {
  if (!state.api || !state.map) return;
  try {
    const { vehicles, replicas, unreachable } = await state.api.json(`/api/maps/${encodeURIComponent(state.map)}/vehicles`);
    state.vehicles = vehicles;
    view?.setVehicles(vehicles);
    // With a replica list (spheremap-web --server A,B,...) each vehicle says which replica streams it.
    const many = replicas > 1;
    $('vehicles').querySelector('tbody').innerHTML = vehicles.map((v) => `<tr><td>${v.id}</td><td>${esc(v.token_id || 'anonymous')}${
      many ? `<br><small>${esc(v.replica)}</small>` : ''}</td><td>${v.speed.toFixed(1)} m/s</td><td>${mb(v.bytes_sent)} MB</td></tr>`).join('') ||
      '<tr><td colspan="4">none streaming</td></tr>';
    if (unreachable && unreachable.length) {
      $('vehicles').querySelector('tbody').insertAdjacentHTML('beforeend',
        `<tr><td colspan="4">unreachable: ${unreachable.map(esc).join(', ')}</td></tr>`);
    }
  } catch (_) { /* as above */ }
}

$('token').addEventListener('change', () => {
  sessionStorage.setItem('spheremap-token', $('token').value.trim());
  loadMaps();
});
$('map').addEventListener('change', () => openMap($('map').value).catch((e) => status(explain(e))));
$('diff').addEventListener('click', highlight);
$('nodiff').addEventListener('click', () => { view?.setDiff(null, []); status(''); });
$('closedetail').addEventListener('click', () => { $('detail').hidden = true; });
$('cloudbtn').addEventListener('click', showCloud);
$('closecloud').addEventListener('click', () => { $('cloud').hidden = true; });
setInterval(pollVehicles, 500);
setInterval(pollChanges, 2000);

window.__inspector = {
  state,
  get view() { return view; },
  stats: () => ({
    ...(view ? view.stats : { firstPaintMs: null }),
    mapSpheres: state.info ? state.info.spheres : null,
    vehicles: state.vehicles.map((v) => ({ id: v.id, position: v.position, speed: v.speed, bytes_sent: v.bytes_sent })),
    cloud: state.cloud,
    feed: state.feed,
  }),
  screenOf: (id) => (view ? view.screenOf(id) : null),
  cloudPixels: () => (cloud ? cloud.drawnPixels() : 0),
};
// The maps the token may read, and the one asked for (?map=) or the first. First paint: a map
// within the sphere budget has its whole graph and tiles asked for before the WebGL context is
// made (the first time), so its start-up overlaps the network.
async function loadMaps() {
  state.api = new Api($('token').value.trim());
  status('');
  try {
    const { maps } = await state.api.json('/api/maps');
    const names = maps.filter((m) => m.available).map((m) => m.name);
    const wanted = new URLSearchParams(location.search).get('map');
    const first = maps.find((m) => m.name === (names.includes(wanted) ? wanted : names[0]));
    let prefetched = null;
    if (first && first.info.bounds && first.info.spheres <= SPHERE_BUDGET) {
      const box = Api.box(mapBox(first.info));
      const n = encodeURIComponent(first.name);
      prefetched = { graph: state.api.json(`/api/maps/${n}/graph?box=${box}`), tiles: state.api.json(`/api/maps/${n}/tiles?box=${box}`) };
      prefetched.graph.catch(() => {});
      prefetched.tiles.catch(() => {});
    }
    const sel = $('map');
    sel.innerHTML = maps.map((m) => `<option ${m.available ? '' : 'disabled'}>${esc(m.name)}</option>`).join('');
    if (!first) { status('no map this token may read'); await views; if (!view) makeView(); return; }
    sel.value = first.name;
    await openMap(first.name, first.info, prefetched);
  } catch (e) {
    await views;
    if (!view) makeView();
    status(explain(e));
  }
}
$('token').value = tokenFromHash();
loadMaps();
