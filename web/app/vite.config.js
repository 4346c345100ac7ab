// The inspector's page, built by `npm run build` (CMake's web_app target) into build/web. The Draco
// decoder (WebAssembly, from the three package) is copied beside the bundle: nothing is fetched
// from elsewhere at run time.
import { readFileSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { defineConfig } from 'vite';

const here = dirname(fileURLToPath(import.meta.url));
const dracoDir = join(here, 'node_modules/three/examples/jsm/libs/draco');

function dracoDecoder() {
  return {
    name: 'spheremap-draco-decoder',
    generateBundle() {
      for (const file of ['draco_decoder.wasm', 'draco_wasm_wrapper.js']) {
        this.emitFile({ type: 'asset', fileName: `draco/${file}`, source: readFileSync(join(dracoDir, file)) });
      }
    },
  };
}

export default defineConfig({
  base: '/',
  plugins: [dracoDecoder()],
  build: { target: 'es2020', chunkSizeWarningLimit: 1024, sourcemap: false },
});
