// The JS core of rpg360 as files, for the two places that ship it: the npm package
// (npm/tools/assemble.mjs) and the browser app (scripts/www_build.sh puts them in the site's
// pkg/, next to the wasm-pack build, so that www/worker.js runs on the same core):
//   core.js, index.js   copied from npm/ (the API and its browser entry)
//   models.js           the models of models-manifest.json as an ES module (no JSON import,
//                       no fetch: every bundler and runtime reads it the same way)
// Usage: node npm/tools/core_files.mjs OUT        (the browser app's files)
import { copyFileSync, readFileSync, writeFileSync, mkdirSync } from 'node:fs';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';

export const root = resolve(dirname(fileURLToPath(import.meta.url)), '..', '..');

/** The core modules every build of rpg360's JS ships (index.js imports core.js, which imports models.js). */
export const CORE_FILES = ['core.js', 'index.js'];

/** Writes models.js from models-manifest.json into `out`; returns the manifest's text. */
export function writeModels(out) {
  const manifestText = readFileSync(join(root, 'models-manifest.json'), 'utf8');
  const manifest = JSON.parse(manifestText);
  if (!Array.isArray(manifest.models)) throw new Error('models-manifest.json has no models array');
  writeFileSync(
    join(out, 'models.js'),
    '// Generated from models-manifest.json by npm/tools/core_files.mjs.\n' +
      `export const MODELS = ${JSON.stringify(manifest.models, null, 1)};\n`,
  );
  return manifestText;
}

/** Copies the core modules and writes models.js into `out`. */
export function writeCore(out) {
  mkdirSync(out, { recursive: true });
  for (const f of CORE_FILES) copyFileSync(join(root, 'npm', f), join(out, f));
  return writeModels(out);
}

if (import.meta.url === pathToFileURL(process.argv[1] ?? '').href) {
  const out = process.argv[2];
  if (!out) throw new Error('usage: node npm/tools/core_files.mjs OUT');
  writeCore(resolve(out));
  console.error(`[core_files] ${[...CORE_FILES, 'models.js'].join(', ')} → ${out}`);
}
