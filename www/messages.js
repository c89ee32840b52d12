// The messages between the page (worker-client.js) and the engine worker (worker.js), defined
// once. Both sides build every message with the constructors below and check every message
// they receive with `checkMessage`, so a misspelt kind or a missing field fails where it is
// made, not as a silent `undefined` on the other side.
//
// page → worker
//   run       id, image (ArrayBuffer of the encoded panorama), model ({ bundled: true } or
//             { name, bytes: ArrayBuffer }), options (estimateDepth options without model,
//             signal, onProgress: the worker adds those), exports (export kinds to write at
//             once and return with the result, which the worker then frees instead of keeping:
//             the tour's runs; [] for the page's own run)
//   cancel    id
//   export    id (of the request), kind (one of `ready.exports`)
//   inspect   id (of the request), bytes (ArrayBuffer of a model file), faceSize
// worker → page
//   ready     version, backendInfo ({ webgpu, reason, threads, simd, threadsReason } or null),
//             memoryWatch (the threaded engine's { memory, index }: npm core memoryWatch(), or
//             null), exports ([{ kind, label, file }]: the npm core's EXPORT_FORMATS)
//   fatal     message (the engine could not start)
//   progress  id, stage, done, total, info: the engine's stages, plus LOAD_STAGE first
//   result    id, the arrays and facts of RESULT_FIELDS; files ([{ kind, file, mime, bytes }] of
//             the run's `exports`), modelSha256 (of the model that ran)
//   error     id, code, message, fatal (the worker is unusable: the page restarts it)
//   exported  id, kind, file, mime, bytes (Uint8Array)
//   export-error  id, kind, message
//   inspected id, description (inspectModel's) or null, message (why not, or null)

/** The worker's own first stage: getting the model (fetching and checking the bundled one). */
export const LOAD_STAGE = 'load';

/** What a result message carries (the depth statistics are computed in the worker). */
export const RESULT_FIELDS = [
  'id', 'width', 'height', 'inputWidth', 'inputHeight', 'backend', 'backendReason', 'method', 'invalidFacePixels', 'timings', 'modelReused',
  'scalesAligned', 'scalesFinal', 'viewerDepthRange', 'workerMs', 'stats', 'statsBefore', 'files', 'modelSha256',
  'depth', 'merged', 'aligned', 'normals', 'confidence', 'rgba',
];

const FIELDS = {
  // page → worker
  run: ['id', 'image', 'model', 'options', 'exports'],
  cancel: ['id'],
  export: ['id', 'kind'],
  inspect: ['id', 'bytes', 'faceSize'],
  // worker → page
  ready: ['version', 'backendInfo', 'memoryWatch', 'exports'],
  fatal: ['message'],
  progress: ['id', 'stage', 'done', 'total', 'info'],
  result: RESULT_FIELDS,
  error: ['id', 'code', 'message', 'fatal'],
  exported: ['id', 'kind', 'file', 'mime', 'bytes'],
  'export-error': ['id', 'kind', 'message'],
  inspected: ['id', 'description', 'message'],
};
const TO_WORKER = ['run', 'cancel', 'export', 'inspect'];
const FROM_WORKER = ['ready', 'fatal', 'progress', 'result', 'error', 'exported', 'export-error', 'inspected'];

/** Throws unless `msg` is a message of one of `types` with exactly its fields. */
export function checkMessage(msg, types) {
  const type = msg?.type;
  if (!types.includes(type)) throw new Error(`unknown message kind '${type}' (known here: ${types.join(', ')})`);
  const want = FIELDS[type];
  const keys = Object.keys(msg).filter((k) => k !== 'type');
  const missing = want.filter((k) => !keys.includes(k));
  const extra = keys.filter((k) => !want.includes(k));
  if (missing.length || extra.length) {
    throw new Error(`message '${type}': ${missing.length ? `missing ${missing.join(', ')}` : ''}${missing.length && extra.length ? '; ' : ''}${extra.length ? `unknown ${extra.join(', ')}` : ''}`);
  }
  return msg;
}

const make = (type) => (fields) => checkMessage({ type, ...fields }, [type]);

/** Messages the page sends. */
export const toWorker = Object.freeze({
  run: make('run'),
  cancel: make('cancel'),
  export: make('export'),
  inspect: make('inspect'),
  kinds: TO_WORKER,
});

/** Messages the worker sends. */
export const fromWorker = Object.freeze({
  ready: make('ready'),
  fatal: make('fatal'),
  progress: make('progress'),
  result: make('result'),
  error: make('error'),
  exported: make('exported'),
  exportError: make('export-error'),
  inspected: make('inspected'),
  kinds: FROM_WORKER,
});
