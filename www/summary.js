import { renderWithDetails, solverInWords } from './friendly.js';

// The facts of a result under the views: which solver ran and why, depth statistics, timings.
export function setupSummary(store) {
  const backendRan = document.getElementById('backend-ran');
  const stats = document.getElementById('stats');
  const timings = document.getElementById('timings').tBodies[0];

  function render() {
    const m = store.result;
    const s = m.stats;
    const threads = store.engine?.threads ?? 1;
    renderWithDetails(backendRan, `${solverInWords(m.backendReason, { ran: m.backend, threads })} Method: ${m.method}.`,
      `${m.backendReason || 'no reason given'}${store.engine ? `; CPU engine: ${store.engine.threadsReason}` : ''}`);
    const f = (x) => (Number.isFinite(x) ? x.toFixed(2) : '—');
    const size = m.inputWidth > m.width ? `${m.inputWidth}×${m.inputHeight} input, worked on at ${m.width}×${m.height}` : `${m.width}×${m.height}`;
    stats.textContent = `${size}, ${s.count} valid pixels; min ${f(s.min)} m, median ${f(s.median)} m, max ${f(s.max)} m` +
      (m.invalidFacePixels ? `; ${m.invalidFacePixels} face pixels had no usable depth and were filled` : '');
    const rows = [];
    const t = m.timings;
    if (t) for (const k of ['decode', 'model', 'split', 'inference', 'prepare', 'align', 'solve', 'total']) if (k in t) rows.push([k, `${(t[k] * 1000).toFixed(0)} ms${k === 'model' && m.modelReused ? ' (compiled by the run before)' : ''}`]);
    rows.push(['page: input → result', `${m.elapsedMs.toFixed(0)} ms`]);
    timings.replaceChildren(...rows.map(([k, v]) => {
      const tr = document.createElement('tr');
      const a = document.createElement('td'); a.textContent = k;
      const b = document.createElement('td'); b.textContent = v;
      tr.append(a, b);
      return tr;
    }));
  }

  store.on('result', render);
  store.on('cleared', () => {
    backendRan.textContent = '';
    stats.textContent = '';
    timings.replaceChildren();
  });
}
