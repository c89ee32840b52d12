// The raw wasm-bindgen bindings (`rpg360/raw`) are typed too. Checked with lib esnext: the
// generated declarations use Symbol.dispose.
import rawInit, { estimateDepth, refineFacesWith, backendInfo, version, RefineOutput } from 'rpg360/raw';

export async function rawUse(png: Uint8Array, model: Uint8Array): Promise<number> {
  await rawInit({ module_or_path: new URL('./rpg360_bg.wasm', import.meta.url) });
  const info = await backendInfo();
  const out: RefineOutput = await estimateDepth(png, model, { method: 'seam' }, undefined);
  const depth: Float32Array = out.depthM();
  out.free();
  console.log(info, version(), typeof refineFacesWith);
  return depth.length;
}
