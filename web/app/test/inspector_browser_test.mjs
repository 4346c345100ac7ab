// The inspector in a real browser: Debian's chromium, headless, driven by playwright-core (no
// browser download), against spheremap-web over a spheremapd with tokens, on the demo's map.
//
//   SPHEREMAP_BIN_DIR=build node web/app/test/inspector_browser_test.mjs
//
// Checks: the demo's map loads and every sphere is drawn (count equal to the map's); clicking a
// sphere shows its panorama, depth and saliency; a tile's point cloud renders non-empty pixels; a
// live `localize --realtime` run appears as a marker that moves; map-diff highlighting marks the
// tiles a re-ingest changed and the change feed lists the new revision. Prints first paint (the
// Performance API mark spheremap-first-paint), the cloud's time from click to drawn, and the
// screenshots' paths (SPHEREMAP_ARTIFACTS, default BIN_DIR/test-artifacts/inspector).
// Env: SPHEREMAP_INSPECTOR_DEMO=DIR reuses a demo output (`spheremap-bench demo --out DIR ...`)
// instead of making the small one (~45 s); CHROMIUM=path (default /usr/bin/chromium).
// Never skips: a missing browser, page or binary is a failure saying what to install.
import { spawn, spawnSync } from 'node:child_process';
import { existsSync, mkdirSync, mkdtempSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import { chromium } from 'playwright-core';

const binDir = resolve(process.env.SPHEREMAP_BIN_DIR || '../../build');
const bin = (name) => join(binDir, 'bin', name);
const browserPath = process.env.CHROMIUM || '/usr/bin/chromium';
const artifacts = resolve(process.env.SPHEREMAP_ARTIFACTS || join(binDir, 'test-artifacts', 'inspector'));
const children = [];
let failures = 0;
let tmp = null;

function check(ok, what, detail = '') {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}${detail ? `: ${detail}` : ''}`);
  if (!ok) failures++;
  return ok;
}

function fatal(message) {
  console.log(`FAIL ${message}`);
  cleanup();
  process.exit(1);
}

function cleanup() {
  for (const c of children) if (c.exitCode === null) c.kill('SIGTERM');
  if (tmp) rmSync(tmp, { recursive: true, force: true });
}

function run(cmd, args, what) {
  const r = spawnSync(cmd, args, { encoding: 'utf8', maxBuffer: 64 << 20 });
  if (r.status !== 0) fatal(`${what} exited ${r.status}: ${(r.stderr || '').slice(-2000)}`);
  return r.stdout;
}

// Starts a server and resolves with the port it prints (`pattern`, group 1).
function startServer(cmd, args, pattern, what) {
  return new Promise((resolvePort, reject) => {
    const c = spawn(cmd, args, { stdio: ['ignore', 'pipe', 'pipe'] });
    children.push(c);
    let out = '';
    let err = '';
    const timer = setTimeout(() => reject(new Error(`${what} printed no port in 20 s: ${err.slice(-1000)}`)), 20000);
    c.stdout.on('data', (d) => {
      out += d;
      const m = out.match(pattern);
      if (m) { clearTimeout(timer); resolvePort(Number(m[1])); }
    });
    c.stderr.on('data', (d) => { err += d; if (err.length > 1e6) err = err.slice(-1e5); });
    c.on('exit', (code) => { clearTimeout(timer); if (code) reject(new Error(`${what} exited ${code}: ${err.slice(-1000)}`)); });
  });
}

// page.waitForFunction evaluates strings, which the page's CSP forbids: poll instead.
async function waitFor(page, fn, arg, ms = 20000, what = fn.toString()) {
  const t0 = Date.now();
  for (;;) {
    const v = await page.evaluate(fn, arg);
    if (v) return v;
    if (Date.now() - t0 > ms) throw new Error(`timed out after ${ms} ms waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 50));
  }
}

async function main() {
  for (const b of ['spheremapd', 'spheremap', 'spheremap-web', 'spheremap-places', 'spheremap-bench']) {
    if (!existsSync(bin(b))) fatal(`${bin(b)} missing: build first (scripts/build.sh)`);
  }
  if (!existsSync(join(binDir, 'share', 'spheremap', 'web', 'index.html'))) {
    fatal(`${binDir}/share/spheremap/web/index.html missing: the page is built by scripts/build.sh (npm ci in web/app, then the web_app target)`);
  }
  if (!existsSync(browserPath)) fatal(`${browserPath} missing: apt-get install chromium (scripts/install-deps.sh does)`);
  mkdirSync(artifacts, { recursive: true });
  tmp = mkdtempSync(join(tmpdir(), 'spheremap-inspector-'));

  // The demo's map (the small city of the CLI test) and its query run.
  let demo = process.env.SPHEREMAP_INSPECTOR_DEMO;
  if (!demo) {
    demo = join(tmp, 'demo');
    const t0 = Date.now();
    run(bin('spheremap-bench'), ['demo', '--out', demo, '--blocks-x', '1', '--blocks-y', '1', '--block-pitch', '50',
      '--sphere-width', '512', '--query-length', '40', '-q'], 'spheremap-bench demo');
    console.log(`demo made in ${((Date.now() - t0) / 1000).toFixed(1)} s`);
  }
  const maps = join(tmp, 'maps');
  mkdirSync(maps);
  run('cp', [join(demo, 'maps', 'city.db'), join(maps, 'city.db')], 'cp');
  const inspect = JSON.parse(run(bin('spheremap'), ['inspect', join(maps, 'city.db'), '--json'], 'spheremap inspect'));
  // A map anchored to the earth (its frame east-north-up at a WGS84 origin): the page draws
  // latitude and longitude lines on it.
  run(bin('spheremap'), ['build-gt', '--input', join(demo, 'world', 'mapping'), '--out', join(maps, 'earth.db'),
    '--stride', '10', '--geodetic-origin', '48.8566,2.3522,35', '-q'], 'build-gt --geodetic-origin');
  const mapSpheres = inspect.spheres ?? inspect.sphere_count;

  // Tokens: the page reads, the vehicle localises, the re-mapping ingests.
  const token = (scope, m = 'city') => JSON.parse(run(bin('spheremap'), ['token', 'create', '--scope', scope, '--maps', m, '--json'], 'token create'));
  const read = token('read', 'city,earth');
  const localize = token('read,localize');
  const ingest = token('ingest');
  writeFileSync(join(tmp, 'tokens'), [read.entry, localize.entry, ingest.entry].join('\n') + '\n');
  const grpcPort = await startServer(bin('spheremapd'), ['--maps', maps, '--listen', '127.0.0.1:0', '--tokens', join(tmp, 'tokens')],
    /port (\d+)/, 'spheremapd');
  const server = `127.0.0.1:${grpcPort}`;
  const webPort = await startServer(bin('spheremap-web'), ['--server', server, '--listen', '127.0.0.1:0'],
    /listening on (\d+)/, 'spheremap-web');
  const url = `http://127.0.0.1:${webPort}/`;

  const browser = await chromium.launch({
    executablePath: browserPath,
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'],
  });
  try {
    const page = await browser.newPage({ viewport: { width: 1400, height: 860 } });
    const errors = [];
    page.on('pageerror', (e) => errors.push(e.message));

    // Without a token: the page says it needs one (spheremapd's UNAUTHENTICATED), nothing drawn.
    await page.goto(url);
    const refused = await waitFor(page, () => document.getElementById('status').textContent, null, 20000, 'the status line');
    check(/token/i.test(refused), 'without a token the page asks for one', refused.split('\n')[0]);

    // With the read token (in the fragment: never sent to the server).
    await page.goto(`${url}#token=${read.token}`);
    await page.reload();
    const stats = await waitFor(page, () => { const s = window.__inspector?.stats(); return s && s.firstPaintMs !== null && s; });
    check(stats.drawnSpheres === mapSpheres && stats.mapSpheres === mapSpheres, 'every sphere of the map drawn',
      `${stats.drawnSpheres} drawn, the map has ${mapSpheres}`);
    check(stats.drawnEdges === inspect.edges, 'every edge drawn', `${stats.drawnEdges} of ${inspect.edges}`);
    // First paint, from a fresh page (the browser's caches of this page are warm now: reported both).
    const cold = stats.firstPaintMs;
    const warmPage = await browser.newPage({ viewport: { width: 1400, height: 860 } });
    await warmPage.goto(`${url}#token=${read.token}`);
    const warm = (await waitFor(warmPage, () => { const s = window.__inspector?.stats(); return s && s.firstPaintMs !== null && s; })).firstPaintMs;
    await warmPage.close();
    console.log(`figure first_paint_ms ${cold.toFixed(0)} (the page reloaded with the token), ${warm.toFixed(0)} (a new page); target < 1000`);
    await page.screenshot({ path: join(artifacts, 'map.png') });

    // Click a sphere in the middle of the map: its panorama, depth and saliency.
    const id = Math.ceil(mapSpheres / 2);
    const at = await page.evaluate((i) => window.__inspector.screenOf(i), id);
    await page.mouse.click(at.x, at.y);
    await waitFor(page, () => ['img-rgb', 'img-depth', 'img-saliency'].every((i) => document.getElementById(i).dataset.loaded === '1'),
      null, 20000, 'the three images');
    const shown = await page.evaluate(() => ({
      title: document.getElementById('dtitle').textContent,
      rgb: [document.getElementById('img-rgb').naturalWidth, document.getElementById('img-rgb').naturalHeight],
      depth: document.getElementById('img-depth').naturalWidth,
      blobs: document.querySelectorAll('#blobs tbody tr').length,
    }));
    check(shown.title === `Sphere ${id}`, 'the clicked sphere is shown', shown.title);
    check(shown.rgb[0] === 512 && shown.rgb[1] === 256, 'its panorama is the 512x256 RGB', shown.rgb.join('x'));
    check(shown.depth === 512 && shown.blobs > 5, 'its depth image and blob list', `${shown.blobs} blobs`);
    await page.screenshot({ path: join(artifacts, 'sphere.png') });

    // The tile's point cloud.
    await page.click('#cloudbtn');
    const cloud = await waitFor(page, () => window.__inspector.stats().cloud, null, 20000, 'the point cloud');
    const pixels = await page.evaluate(() => window.__inspector.cloudPixels());
    check(cloud.points > 1000 && pixels > 1000, 'the tile cloud renders', `${cloud.points} points, ${pixels} lit pixels`);
    console.log(`figure cloud_shown_ms ${cloud.ms.toFixed(0)} (${cloud.points} points, ${cloud.bytes} bytes of Draco); target < 1000`);
    await page.screenshot({ path: join(artifacts, 'cloud.png') });
    await page.click('#closecloud');

    // A live vehicle: localize --realtime against the server; its marker must move.
    const loc = spawn(bin('spheremap-places'), ['localize', '--server', server, '--token', localize.token, '--map', 'city',
      '--input', join(demo, 'world', 'query0'), '--out', join(tmp, 'traj.txt'), '--init-from-gt', '--realtime', '-q'],
      { stdio: ['ignore', 'ignore', 'pipe'] });
    children.push(loc);
    let locErr = '';
    loc.stderr.on('data', (d) => { locErr += d; });
    const seen = [];
    const t0 = Date.now();
    while (loc.exitCode === null && Date.now() - t0 < 60000) {
      const v = await page.evaluate(() => window.__inspector.stats().vehicles);
      if (v.length && v[0].position) seen.push({ t: Date.now() - t0, id: v[0].id, p: v[0].position, bytes: v[0].bytes_sent });
      if (seen.length === 8) await page.screenshot({ path: join(artifacts, 'vehicle.png') });
      await new Promise((r) => setTimeout(r, 100));
    }
    await new Promise((r) => (loc.exitCode === null ? loc.on('exit', r) : r()));
    check(loc.exitCode === 0, 'localize ran', locErr.slice(-300));
    const moved = seen.length ? Math.hypot(seen.at(-1).p[0] - seen[0].p[0], seen.at(-1).p[1] - seen[0].p[1]) : 0;
    const distinct = new Set(seen.map((s) => s.p.join(','))).size;
    check(seen.length >= 3 && distinct >= 3 && moved > 5, 'the vehicle appears and its marker moves',
      `${seen.length} samples, ${distinct} positions, ${moved.toFixed(1)} m, ${seen.at(-1)?.bytes ?? 0} bytes streamed`);
    const gone = await waitFor(page, () => window.__inspector.stats().vehicles.length === 0, null, 10000, 'the vehicle to leave');
    check(gone, 'the marker goes when the stream ends');

    // Re-mapping: two spheres re-made from the mapping run's ground truth replace the map's 1 and 2;
    // the change feed shows the new revision and map-diff highlights the tiles it changed.
    const before = (await page.evaluate(() => window.__inspector.state.revision));
    run(bin('spheremap'), ['build-gt', '--input', join(demo, 'world', 'mapping'), '--out', join(tmp, 'remap.db'),
      '--stride', '1000', '-q'], 'build-gt');
    run(bin('spheremap'), ['ingest', join(tmp, 'remap.db'), '--server', server, '--token', ingest.token, '--map', 'city',
      '--replace', '-q'], 'ingest --replace');
    const feed = await waitFor(page, (r) => window.__inspector.state.revision > r && window.__inspector.stats().feed, before, 10000, 'the change feed');
    check(feed.length >= 1 && feed[0].revision > before, 'the change feed lists the new revision', JSON.stringify(feed));
    await page.fill('#since', String(before));
    await page.click('#diff');
    const status = await waitFor(page, () => /tiles? changed/.test(document.getElementById('status').textContent) &&
      document.getElementById('status').textContent, null, 10000, 'the diff');
    const changed = await page.evaluate(() => window.__inspector.view.changedTiles.size);
    check(changed >= 1 && changed < inspect.tiles, 'map-diff highlights the changed tiles only', `${status}; ${changed} of ${inspect.tiles} tiles`);
    await page.screenshot({ path: join(artifacts, 'diff.png') });

    // The georeferenced map: WGS84 lines and their labels over the metric axes.
    await page.goto(`${url}?map=earth`);
    const geo = await waitFor(page, () => {
      const v = window.__inspector?.view;
      return v && v.stats.firstPaintMs !== null && v.geoLines.length > 0 &&
        { lines: v.geoLines.length, labels: [...document.querySelectorAll('#labels span.geo')].map((e) => e.textContent) };
    }, null, 20000, 'the WGS84 lines');
    check(geo.lines >= 2 && geo.labels.some((t) => /^48\.\d+°N$/.test(t)) && geo.labels.some((t) => /^2\.\d+°E$/.test(t)),
      'WGS84 lines on the anchored map', `${geo.lines} lines, labels ${geo.labels.join(' ')}`);
    await page.screenshot({ path: join(artifacts, 'earth.png') });
    check(errors.length === 0, 'no script error on the page', errors.join(' | '));
  } finally {
    await browser.close();
  }
  console.log(`screenshots in ${artifacts}`);
}

main()
  .catch((e) => { console.log(`FAIL ${e.stack || e}`); failures++; })
  .finally(() => {
    cleanup();
    console.log(failures ? `${failures} check(s) failed` : 'all checks passed');
    process.exit(failures ? 1 : 0);
  });
