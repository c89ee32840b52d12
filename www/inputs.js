// The inputs: the panorama (file picker, drop zone, the sample), the model (the bundled one or
// an .onnx file, picked or dropped), the facts of an unknown model and the settings. A new
// panorama emits 'panorama' on the store; `runSettings()` says what the next run uses.
const MAX_FILE_BYTES = 256 * 1024 * 1024;

const codedError = (message, code) => Object.assign(new Error(message), { code });

async function readFile(file) {
  if (file.size > MAX_FILE_BYTES) throw codedError(`${file.name} is ${(file.size / 2 ** 20).toFixed(0)} MB; the limit is ${MAX_FILE_BYTES / 2 ** 20} MB`, 'TOO_LARGE');
  return file.arrayBuffer();
}

const isModelName = (name) => /\.onnx$/i.test(name);

/** "a, b, c" → three numbers, or undefined when empty; `what` names the field in the error. */
function numbers(text, count, what, test = Number.isFinite) {
  const v = text.trim();
  if (!v) return undefined;
  const a = v.split(/[\s,]+/).map(Number);
  if (a.length !== count || !a.every(test)) throw codedError(`${what} needs ${count} numbers; got "${v}"`, 'BAD_OPTION');
  return a;
}

/** Every file under a dropped FileSystemEntry (folders read recursively, in batches). */
async function filesOfEntry(entry) {
  if (entry.isFile) return [await new Promise((resolve, reject) => entry.file(resolve, reject))];
  const reader = entry.createReader();
  const out = [];
  for (;;) {
    const batch = await new Promise((resolve, reject) => reader.readEntries(resolve, reject));
    if (!batch.length) return out;
    for (const e of batch) out.push(...(await filesOfEntry(e)));
  }
}

export function setupInputs(store, status) {
  const $ = (id) => document.getElementById(id);
  const el = {
    drop: $('drop'), pano: $('pano-input'), sample: $('sample'), panoName: $('pano-name'),
    model: $('model-input'), modelName: $('model-name'), method: $('method'), backend: $('backend'), workingWidth: $('working-width'), views: $('views'), iterations: $('iterations'),
    depthRange: $('depth-range'), folder: $('folder-input'),
  };

  function setPanorama(name, bytes) {
    store.panorama = { name, bytes };
    el.panoName.textContent = `Panorama: ${name} (${(bytes.byteLength / 1024).toFixed(0)} KB)`;
    store.emit('panorama', store.panorama);
  }

  function setModelFile(name, bytes) {
    store.modelFile = { name, bytes };
    document.querySelector('input[name=model][value=file]').checked = true;
    el.modelName.textContent = `Model: ${name} (${(bytes.byteLength / 2 ** 20).toFixed(1)} MB)`;
    store.emit('model-file', store.modelFile);
  }

  async function takeFiles(files) {
    const panos = [];
    for (const f of files) {
      try {
        if (isModelName(f.name)) setModelFile(f.name, await readFile(f));
        else panos.push(f);
      } catch (e) { status.show(e.message, e.code); }
    }
    // Several panoramas (or a folder) make a tour: queued, stored, run one after another.
    if (panos.length > 1) { store.emit('tour-add', panos); return; }
    const pano = panos[0];
    if (pano) {
      try { setPanorama(pano.name, await readFile(pano)); } catch (e) { status.show(e.message, e.code); status.state = 'error'; }
    }
  }

  el.pano.addEventListener('change', () => { if (el.pano.files.length) takeFiles([...el.pano.files]); el.pano.value = ''; });
  el.model.addEventListener('change', async () => {
    const f = el.model.files[0];
    el.model.value = '';
    if (!f) return;
    try { setModelFile(f.name, await readFile(f)); } catch (e) { status.show(e.message, e.code); }
  });
  for (const t of ['dragenter', 'dragover']) el.drop.addEventListener(t, (e) => { e.preventDefault(); el.drop.classList.add('over'); });
  for (const t of ['dragleave', 'drop']) el.drop.addEventListener(t, () => el.drop.classList.remove('over'));
  el.drop.addEventListener('drop', async (e) => {
    e.preventDefault();
    const entries = [...e.dataTransfer.items].map((i) => i.webkitGetAsEntry?.()).filter(Boolean);
    if (entries.some((x) => x.isDirectory)) {
      try {
        const files = (await Promise.all(entries.map(filesOfEntry))).flat().filter((f) => /\.(png|jpe?g)$/i.test(f.name));
        files.sort((a, b) => a.webkitRelativePath.localeCompare(b.webkitRelativePath) || a.name.localeCompare(b.name));
        store.emit('tour-add', files);
      } catch (err) { status.show(`The dropped folder could not be read: ${err.message}`, 'TOUR'); }
    } else takeFiles([...e.dataTransfer.files]);
  });
  el.folder.addEventListener('change', () => {
    const files = [...el.folder.files].filter((f) => /\.(png|jpe?g)$/i.test(f.name)).sort((a, b) => a.webkitRelativePath.localeCompare(b.webkitRelativePath));
    el.folder.value = '';
    if (files.length) store.emit('tour-add', files);
    else status.show('That folder has no .png or .jpg panorama.', 'TOUR');
  });
  // A file dropped anywhere else must not navigate away from the page.
  window.addEventListener('dragover', (e) => e.preventDefault());
  window.addEventListener('drop', (e) => e.preventDefault());

  el.sample.addEventListener('click', async () => {
    el.sample.disabled = true;
    try {
      const r = await fetch('sample/da2_a0.png');
      if (!r.ok) throw new Error(`the sample panorama could not be loaded (HTTP ${r.status})`);
      setPanorama('sample da2_a0.png', await r.arrayBuffer());
    } catch (e) { status.show(e.message, 'SAMPLE'); status.state = 'error'; } finally { el.sample.disabled = false; }
  });

  function factsFromForm() {
    const facts = {};
    const multiple = $('f-multiple').value.trim();
    if (multiple) facts.inputMultiple = Number(multiple);
    const size = $('f-size').value.trim();
    if (size) {
      const hw = size.split(/[x×, ]+/).map(Number);
      if (hw.length !== 2 || !hw.every((x) => Number.isInteger(x) && x > 0)) throw codedError(`Fixed input "${size}": give height×width, e.g. 616x1064`, 'BAD_OPTION');
      facts.inputSize = hw;
    }
    const scale = $('f-scale').value.trim();
    if (scale) facts.inputScale = Number(scale);
    const mean = numbers($('f-mean').value, 3, 'mean');
    if (mean) facts.inputMean = mean;
    const std = numbers($('f-std').value, 3, 'std');
    if (std) facts.inputStd = std;
    const meaning = $('f-meaning').value;
    if (meaning) facts.outputMeaning = meaning;
    return Object.keys(facts).length ? facts : undefined;
  }

  return {
    /**
     * What the next run uses: { model: { bundled: true } | { name, bytes }, options } with the
     * estimateDepth options of the form (the worker adds model, signal and onProgress).
     * Throws a coded error when the form is not usable.
     */
    runSettings() {
      const useFile = document.querySelector('input[name=model]:checked').value === 'file';
      if (useFile && !store.modelFile) throw codedError('"My own ONNX file" is selected but no model file was chosen', 'NO_MODEL');
      const options = { method: el.method.value, backend: el.backend.value, workingWidth: Number(el.workingWidth.value), views: Number(el.views.value) };
      const iterations = numbers(el.iterations.value, 3, 'Iterations per level (coarse, middle, full size; e.g. 300,150,30)', (x) => Number.isInteger(x) && x >= 1);
      if (iterations) options.params = { iterations };
      const range = numbers(el.depthRange.value, 2, 'Valid depth (min,max in metres; e.g. 0.01,10)', (x) => Number.isFinite(x) && x > 0);
      if (range) {
        if (!(range[0] < range[1])) throw codedError(`Valid depth: the minimum ${range[0]} m must be below the maximum ${range[1]} m`, 'BAD_OPTION');
        options.params = { ...options.params, minDepthM: range[0], maxDepthM: range[1] };
      }
      const facts = useFile ? factsFromForm() : undefined;
      if (facts) options.facts = facts;
      return { model: useFile ? { name: store.modelFile.name, bytes: store.modelFile.bytes } : { bundled: true }, options };
    },
  };
}
