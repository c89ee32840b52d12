// Uses the whole public API of `rpg360` as a TypeScript program would; scripts/npm_test.sh
// type-checks it with `tsc --noEmit --strict` against the installed package (never run), with
// only the es2022 and dom libs (what a plain browser project has).
// The @ts-expect-error lines check that the types are tight: if one of those lines type-checks,
// tsc reports the directive as unused and the test fails.
import type { ModelDescription } from 'rpg360';
import init, {
  RPG360Error,
  backendInfo,
  estimateDepth,
  inspectModel,
  listModels,
  loadModel,
  refineFaces,
  synthRoom,
  toEXR,
  toGLB,
  toNormalsPNG,
  toPLY,
  toPNG16,
  toPNG16Full,
  version,
  type DepthResult,
  type ErrorCode,
  type EstimateOptions,
  type ModelInfo,
  type PanoramaInput,
  type ProgressCallback,
  type SolverParams,
  type Stage,
} from 'rpg360';

function describe(code: ErrorCode): string {
  switch (code) {
    case 'BAD_IMAGE':
    case 'BAD_ASPECT':
    case 'TOO_LARGE':
    case 'TOO_SMALL':
      return 'choose another panorama';
    case 'BAD_MODEL':
    case 'MODEL_OUTPUT':
    case 'MODEL_FETCH':
      return 'choose another model';
    case 'CANCELLED':
      return 'cancelled';
    case 'GPU_UNAVAILABLE':
      return 'try backend cpu';
    case 'OUT_OF_MEMORY':
      return 'try a smaller workingWidth';
    case 'STALLED':
      return 'the run hung: try again, or backend cpu';
    case 'BAD_OPTION':
    case 'SOLVE_FAILED':
    case 'INTERNAL':
    case 'NOT_INITIALISED':
    case 'INIT_FAILED':
    case 'UNSUPPORTED':
    case 'FREED':
      return 'bug or environment';
  }
}

export async function everything(file: Blob, bitmap: ImageBitmap, modelBytes: Uint8Array): Promise<Uint8Array<ArrayBuffer>[]> {
  await init();
  await init(new URL('https://example.org/rpg360_bg.wasm'));
  await init(new Uint8Array(8));
  await init(fetch('/rpg360_bg.wasm'));
  await init(undefined, { threads: 'auto' });
  await init(undefined, { threads: false });
  await init(new URL('https://example.org/rpg360_bg.wasm'), { threads: 4, threadsSource: new URL('https://example.org/threads/rpg360_bg.wasm') });
  const v: string = version();
  const info: { webgpu: boolean; reason: string; threads: number; simd: boolean; threadsReason: string } = await backendInfo();
  const models: ModelInfo[] = listModels();
  const verified: string[] = models.filter((m) => m.verified && m.sha256 !== null).map((m) => m.id);
  const fetched = await loadModel('fastdepth', { url: '/models/fastdepth.onnx', signal: AbortSignal.timeout(60_000) });

  const stages: Stage[] = ['model'];
  const onProgress: ProgressCallback = (stage, done, total, extra) => {
    stages.push(stage);
    if (stage === 'solve' && extra?.loss !== undefined) console.log(extra.level, extra.levels, extra.loss.toFixed(4), done / total);
  };
  const params: SolverParams = { iterations: [10, 10, 10], learningRates: [0.01, 0.01, 0.005], wPlanar: 1, cameraHeightM: 1.6 };
  const controller = new AbortController();
  const options: EstimateOptions = {
    model: modelBytes,
    backend: 'auto',
    method: 'rpg360',
    faceSize: 256,
    params,
    maxPixels: 2048 * 1024,
    workingWidth: 1024,
    onProgress,
    signal: controller.signal,
    stallSeconds: 120,
  };

  const inputs: PanoramaInput[] = [
    file,
    await file.arrayBuffer(),
    new Uint8Array(await file.arrayBuffer()),
    new ImageData(64, 32),
    bitmap,
    { width: 64, height: 32, data: new Uint8Array(64 * 32 * 4) },
    synthRoom(1, 256),
  ];
  const results: DepthResult[] = [];
  for (const image of inputs) results.push(await estimateDepth(image, options));
  results.push(await estimateDepth(file, { model: 'fastdepth', modelUrl: '/fastdepth.onnx', fetch: (u, i) => fetch(u, i) }));
  results.push(await estimateDepth(file, { model: new Blob([fetched]), facts: { inputMultiple: 32, inputScale: 1 / 255, inputMean: [0, 0, 0], inputStd: [1, 1, 1], outputMeaning: 'metric_depth' } }));
  results.push(await estimateDepth(file, { model: fetched.buffer as ArrayBuffer, backend: 'cpu', method: 'naive' }));

  const F = 64;
  const depthFaces = Array.from({ length: 6 }, () => new Float32Array(F * F).fill(2));
  const normalFaces = Array.from({ length: 6 }, () => new Float32Array(F * F * 3));
  results.push(await refineFaces(file, depthFaces, normalFaces, { method: 'seam', backend: 'webgpu', params, signal: controller.signal }));
  results.push(await refineFaces(bitmap, depthFaces));
  results.push(await refineFaces(file, [[1, 2], [1], [1], [1], [1], [1]], null, {}));

  const out: Uint8Array<ArrayBuffer>[] = [];
  for (const r of results) {
    const depth: Float32Array = r.depth;
    const normals: Float32Array = r.normals;
    const confidence: Float32Array = r.confidence;
    const n: number = r.width * r.height + depth.length + normals.length + confidence.length + r.invalidFacePixels;
    const scale: number = r.scales.aligned[0] / r.scales.final[5];
    const backend: 'webgpu' | 'cpu' = r.backend;
    const why: string = r.backendReason;
    const total: number = r.timings.total + (r.timings.solve ?? 0);
    const reused: boolean = r.modelReused;
    const merged: Float32Array = r.mergedDepth;
    const aligned: Float32Array = r.alignedDepth;
    const rgba: Uint8Array = r.rgba;
    console.log(n, scale, backend, why, total, reused, merged.length, aligned.length, rgba.length, r.method satisfies 'naive' | 'seam' | 'rpg360');
    out.push(toPLY(r), toGLB(r), toPNG16(r), toPNG16Full(r), toEXR(r), toNormalsPNG(r));
    const sizes: [number, number, number, number] = [r.width, r.height, r.inputWidth, r.inputHeight];
    void sizes;
    r.free();
  }

  try {
    await estimateDepth(file, { model: 'fastdepth' });
  } catch (e) {
    if (e instanceof RPG360Error) {
      const code: ErrorCode = e.code;
      console.log(describe(code), e.name, e.message, e.cause);
    }
  }
  const mine = new RPG360Error('BAD_OPTION', 'made here', { cause: 1 });
  console.log(mine instanceof Error, v, info.webgpu, verified, stages);

  // outputs go into a Blob / Response without a cast
  const blob = new Blob([out[1]], { type: 'model/gltf-binary' });
  const again = new Response(results[0].depth).body;
  console.log(blob.size, again);

  // -------- what must not type-check
  // @ts-expect-error threads is 'auto', false or a number
  await init(undefined, { threads: 'many' });
  // @ts-expect-error the model is required
  await estimateDepth(file, {});
  // @ts-expect-error no such backend
  await estimateDepth(file, { model: modelBytes, backend: 'gpu' });
  // @ts-expect-error no such method
  await estimateDepth(file, { model: modelBytes, method: 'best' });
  // @ts-expect-error a number is not an image
  await estimateDepth(42, { model: modelBytes });
  // @ts-expect-error iterations are three numbers
  await estimateDepth(file, { model: modelBytes, params: { iterations: [10, 10] } });
  // @ts-expect-error a misspelt option (refused at run time too, with BAD_OPTION)
  await estimateDepth(file, { model: modelBytes, methd: 'seam' });
  // @ts-expect-error refineFaces takes no model facts
  await refineFaces(file, depthFaces, null, { facts: { inputMultiple: 32 } });
  // @ts-expect-error unknown solver parameter
  await estimateDepth(file, { model: modelBytes, params: { iterationz: [1, 1, 1] } });
  // @ts-expect-error unknown code
  const wrong: ErrorCode = 'OOPS';
  // @ts-expect-error depth is read-only
  results[0].depth = new Float32Array(1);
  // @ts-expect-error exports take a result
  toPLY(new Float32Array(4));
  // @ts-expect-error backendInfo is async
  const sync: { webgpu: boolean } = backendInfo();
  console.log(wrong, sync);
  return out;
}

export async function describeFirst(bytes: Uint8Array): Promise<string> {
  const d: ModelDescription = await inspectModel(bytes, { faceSize: 384 });
  const seconds: number | undefined = d.estimate?.wasmSeconds;
  // @ts-expect-error recognisedBy is one of three values
  const wrong: typeof d.recognisedBy = 'name';
  return `${d.family ?? 'unknown'} ${d.meaning ?? '?'} ${d.normals} ${seconds ?? 0} ${d.missingFacts.join()} ${wrong}`;
}
