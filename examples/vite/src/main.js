// Shows the depth map of a panorama, computed by rpg360 in a module worker.
// URL parameters: ?backend=auto|webgpu|cpu &width=1024 (the panorama is scaled to it) &faceSize=N
// &auto=1 (run at once on public/panorama.png, or a synthetic room when there is none).
const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const canvas = $('depth');
const status = (s) => ($('status').textContent = s);

const worker = new Worker(new URL('./worker.js', import.meta.url), { type: 'module' });

// A perceptual colour map (near = yellow, far = dark blue), on log depth between the 2nd and
// 98th percentiles so that one far window does not wash the room out.
function drawDepth(depth, width, height) {
  const logs = Float32Array.from(depth, (d) => Math.log(d)).sort();
  const lo = logs[Math.floor(logs.length * 0.02)];
  const hi = logs[Math.floor(logs.length * 0.98)];
  const img = new ImageData(width, height);
  for (let i = 0; i < depth.length; i++) {
    const t = Math.min(1, Math.max(0, (Math.log(depth[i]) - lo) / (hi - lo || 1)));
    img.data[i * 4 + 0] = 255 * Math.min(1, 1.6 * (1 - t) ** 1.2);
    img.data[i * 4 + 1] = 255 * (0.95 * (1 - t) ** 0.7);
    img.data[i * 4 + 2] = 255 * (0.25 + 0.45 * Math.sin(Math.PI * t));
    img.data[i * 4 + 3] = 255;
  }
  canvas.width = width;
  canvas.height = height;
  canvas.getContext('2d').putImageData(img, 0, 0);
}

worker.onmessage = ({ data: m }) => {
  if (m.type === 'info') status(`rpg360 ${m.version}; WebGPU: ${m.info.webgpu ? 'yes' : 'no'} (${m.info.reason})`);
  else if (m.type === 'progress') {
    $('stage').textContent = `${m.stage} ${m.done}/${m.total}`;
    $('bar').value = m.total ? m.done / m.total : 0;
  } else if (m.type === 'done') {
    drawDepth(m.depth, m.width, m.height);
    const sorted = Float32Array.from(m.depth).sort();
    const median = sorted[sorted.length >> 1];
    const t = Object.entries(m.timings).map(([k, v]) => `${k} ${v.toFixed(2)} s`).join(', ');
    status(`${m.width}×${m.height}, median depth ${median.toFixed(2)} m\nbackend ${m.backend} (${m.backendReason})\n${t}`);
    canvas.dataset.state = 'done';
    canvas.dataset.backend = m.backend;
    canvas.dataset.median = String(median);
    $('cancel').disabled = true;
  } else if (m.type === 'error') {
    status(`error ${m.code}: ${m.message}`);
    canvas.dataset.state = m.code === 'CANCELLED' ? 'cancelled' : 'error';
    $('cancel').disabled = true;
  }
};

async function sameOrigin(path) {
  const r = await fetch(path);
  const type = r.headers.get('content-type') || '';
  return r.ok && !type.includes('text/html') ? r.blob() : null; // (a dev server answers index.html for a missing file)
}

async function run() {
  canvas.dataset.state = 'running';
  $('cancel').disabled = false;
  const panorama = $('pano').files[0] ?? (await sameOrigin('panorama.png'));
  const modelFile = $('model').files[0] ?? (await sameOrigin('fastdepth.onnx'));
  const model = modelFile ? new Uint8Array(await modelFile.arrayBuffer()) : undefined;
  const width = Number(params.get('width') || 1024);
  const faceSize = params.get('faceSize') ? Number(params.get('faceSize')) : undefined;
  status(`running on ${panorama ? 'the panorama' : 'a synthetic room'} at ${width}×${width / 2}…`);
  worker.postMessage(
    { type: 'run', panorama, model, width, faceSize, backend: params.get('backend') || 'auto' },
    model ? [model.buffer] : [],
  );
}

$('run').onclick = run;
$('cancel').onclick = () => worker.postMessage({ type: 'cancel' });
if (params.get('auto')) run();
else status('choose a panorama and a model (or put panorama.png and fastdepth.onnx in public/), then Estimate depth');
