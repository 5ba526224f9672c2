// Screenshot of the Rerun web viewer showing a recording: node shot.js URL OUT.png [WAIT_S]
// Uses the machine's Chromium (Debian package `chromium`) with software WebGL (SwiftShader).
const { chromium } = require('playwright-core');
(async () => {
  const [url, out, wait] = process.argv.slice(2);
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'],
  });
  const page = await browser.newPage({ viewport: { width: 1600, height: 1000 } });
  page.on('console', (m) => { if (m.type() === 'error') console.error('viewer:', m.text()); });
  await page.goto(url);
  await page.waitForTimeout(1000 * Number(wait || 45));
  await page.screenshot({ path: out });
  await browser.close();
})().catch((e) => { console.error(e); process.exit(1); });
