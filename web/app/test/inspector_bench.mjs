// How the inspector holds up on a large map (prints figures; no timing is asserted):
//
//   node web/app/test/inspector_bench.mjs --maps DIR [--map NAME] [--bin-dir build]
//
// DIR holds the map (e.g. bench-store's 1,000,000-sphere map: `spheremap-bench bench-store
// --work W --keep`, then a folder with a link to W/bench.db). It starts spheremapd and
// spheremap-web on loopback (no tokens), opens the page in Debian's chromium (headless) and prints:
// first paint (Performance API) and its level of detail; the time to zoom from the whole map to a
// street (spheres drawn); pans of half a screen at the street level (median and worst redraw, the
// new tiles' graphs fetched); and the draw call's time at each level.
import { spawn } from 'node:child_process';
import { join, resolve } from 'node:path';
import { chromium } from 'playwright-core';

const arg = (name, fallback) => {
  const i = process.argv.indexOf(name);
  return i > 0 ? process.argv[i + 1] : fallback;
};
const binDir = resolve(arg('--bin-dir', process.env.SPHEREMAP_BIN_DIR || '../../build'));
const mapsDir = resolve(arg('--maps', ''));
const mapName = arg('--map', 'bench');
const children = [];

function start(cmd, args, pattern) {
  return new Promise((ok, fail) => {
    const c = spawn(cmd, args, { stdio: ['ignore', 'pipe', 'ignore'] });
    children.push(c);
    let out = '';
    c.stdout.on('data', (d) => { out += d; const m = out.match(pattern); if (m) ok(Number(m[1])); });
    c.on('exit', (code) => fail(new Error(`${cmd} exited ${code}`)));
  });
}

async function waitFor(page, fn, arg2, ms = 60000) {
  const t0 = Date.now();
  for (;;) {
    const v = await page.evaluate(fn, arg2);
    if (v) return v;
    if (Date.now() - t0 > ms) throw new Error(`timeout: ${fn}`);
    await new Promise((r) => setTimeout(r, 20));
  }
}

const median = (a) => [...a].sort((x, y) => x - y)[Math.floor(a.length / 2)];

try {
  const grpc = await start(join(binDir, 'bin', 'spheremapd'), ['--maps', mapsDir, '--listen', '127.0.0.1:0', '--no-request-log'], /port (\d+)/);
  const web = await start(join(binDir, 'bin', 'spheremap-web'), ['--server', `127.0.0.1:${grpc}`, '--listen', '127.0.0.1:0', '--no-request-log'], /listening on (\d+)/);
  const browser = await chromium.launch({ executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'] });
  const page = await browser.newPage({ viewport: { width: 1400, height: 860 } });
  await page.goto(`http://127.0.0.1:${web}/?map=${encodeURIComponent(mapName)}`);
  const first = await waitFor(page, () => { const s = window.__inspector?.stats(); return s && s.firstPaintMs !== null && s; });
  console.log(`map ${mapName}: ${first.mapSpheres} spheres`);
  console.log(`first_paint_ms ${first.firstPaintMs.toFixed(0)} (level ${first.lod}), draw ${first.renderMs.toFixed(1)} ms; marks ${
    JSON.stringify(await page.evaluate(() => performance.getEntriesByType('mark').map((m) => [m.name.replace('spheremap-', ''), Math.round(m.startTime)])))}`);
  if (process.env.VERBOSE) console.log(JSON.stringify(await page.evaluate(() => [performance.getEntriesByType('navigation').map((e) => [e.responseEnd, e.domInteractive, e.domContentLoadedEventEnd].map(Math.round)), performance.getEntriesByType('resource').map((e) => [e.name.split('/').pop().slice(0, 30), Math.round(e.startTime), Math.round(e.responseEnd)])])));
  // Zoom to a street: 0.1 m per pixel around the map's first sphere region.
  const zoom = async (x, y, mpp) => {
    const before = await page.evaluate(() => window.__inspector.stats().refreshes);
    const t0 = Date.now();
    await page.evaluate(([cx, cy, m]) => {
      const v = window.__inspector.view;
      v.centre.set(cx, cy);
      v.mpp = m;
      v.updateCamera();
      v.refresh();
    }, [x, y, mpp]);
    const s = await waitFor(page, (b) => { const st = window.__inspector.stats(); return (st.refreshes > b || st.errors) && st; }, before);
    if (s.errors) throw new Error(`the page failed: ${s.lastError}`);
    return { wall: Date.now() - t0, ...s };
  };
  const info = await page.evaluate(() => window.__inspector.state.info);
  // A street 1 km into the map (or the middle of a smaller one).
  const cx = Math.min(info.bounds.min[0] + 1000, (info.bounds.min[0] + info.bounds.max[0]) / 2);
  const cy = Math.min(info.bounds.min[1] + 1000, (info.bounds.min[1] + info.bounds.max[1]) / 2);
  for (const mpp of [2, 0.5, 0.15]) {
    const z = await zoom(cx, cy, mpp);
    console.log(`zoom to ${mpp} m/px: level ${z.lod}, ${z.drawnSpheres} spheres drawn, ${z.tilesLoaded} tile graphs held, refresh ${z.lastRefreshMs.toFixed(0)} ms (wall ${z.wall} ms), draw ${z.renderMs.toFixed(1)} ms`);
  }
  const pans = [];
  const draws = [];
  let x = cx;
  for (let i = 0; i < 10; i++) {
    x += 700 * 0.15 / 2;  // half a screen
    const z = await zoom(x, cy, 0.15);
    pans.push(z.lastRefreshMs);
    draws.push(z.renderMs);
  }
  console.log(`pan half a screen at 0.15 m/px (x10): refresh median ${median(pans).toFixed(0)} ms, worst ${Math.max(...pans).toFixed(0)} ms; draw median ${median(draws).toFixed(1)} ms`);
  // A tile's cloud, from the click to drawn (a sphere of the view selected first).
  await page.evaluate(() => { const v = window.__inspector.view; v.select(v.nodes[Math.floor(v.nodes.length / 2)]); });
  await waitFor(page, () => document.getElementById('img-rgb').dataset.loaded === '1' || document.getElementById('img-rgb').alt.includes(':'));
  await page.click('#cloudbtn');
  const cloud = await waitFor(page, () => window.__inspector.stats().cloud);
  console.log(cloud.error ? `tile cloud: none (${cloud.error})`
                          : `tile cloud: ${cloud.points} points, ${cloud.bytes} bytes, shown ${cloud.ms.toFixed(0)} ms after the click`);
  await page.click('#closecloud');
  const back = await zoom(cx, cy, 20);
  console.log(`zoom out to 20 m/px: level ${back.lod}, refresh ${back.lastRefreshMs.toFixed(0)} ms, draw ${back.renderMs.toFixed(1)} ms`);
  await page.screenshot({ path: join(binDir, 'inspector_bench.png') });
  await browser.close();
} finally {
  for (const c of children) c.kill('SIGTERM');
}
