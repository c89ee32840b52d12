import { defineConfig } from 'vite';

export default defineConfig({
  // rpg360 finds its .wasm with `new URL('./rpg360_bg.wasm', import.meta.url)`; Vite's dev-time
  // dependency pre-bundling would move the module away from that file, so leave it out.
  optimizeDeps: { exclude: ['rpg360'] },
  // the depth runs in a module worker that imports rpg360 (ES module workers)
  worker: { format: 'es' },
  build: { target: 'es2022' },
});
