import { chromium } from 'playwright-core';
const browser = await chromium.launch({ executablePath: '/usr/bin/chromium', args: ['--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--no-sandbox'] });
for (let k = 0; k < 2; k++) {
const page = await browser.newPage({ viewport: { width: 1400, height: 860 } });
await page.goto('http://127.0.0.1:8090/');
for (;;) { const v = await page.evaluate(() => window.__inspector && window.__inspector.stats().firstPaintMs); if (v) break; await new Promise(r => setTimeout(r, 50)); }
console.log(JSON.stringify(await page.evaluate(() => ({ fp: window.__inspector.stats().firstPaintMs, marks: performance.getEntriesByType("mark").map(m => [m.name, Math.round(m.startTime)]), nav: performance.getEntriesByType('navigation').map(e => [e.responseEnd, e.domContentLoadedEventEnd]), res: performance.getEntriesByType('resource').map(e => [e.name.replace('http://127.0.0.1:8090',''), Math.round(e.startTime), Math.round(e.responseEnd)]) }))));
await page.close();
}
await browser.close();
