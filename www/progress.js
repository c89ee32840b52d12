// The progress list: one row per stage (the worker's LOAD_STAGE, then the engine's stages), each
// with a bar and a detail line; a finished stage shows the time it took as seen by the page.
// `start()` returns the tracker of one run, whose `seen` summary (calls, last done/total, solve
// levels per stage) is a test hook (window.rpg360Result.progress).
import { LOAD_STAGE } from './messages.js';

const STAGES = [
  [LOAD_STAGE, 'Model'], ['decode', 'Decode'], ['model', 'Model + solver'], ['split', 'Cube faces'], ['inference', 'Inference'],
  ['prepare', 'Merge + graph'], ['align', 'Face alignment'], ['solve', 'Optimisation'],
];

export function createProgress() {
  const section = document.getElementById('progress');
  const list = document.getElementById('stages');

  function mark(key, detail, fraction) {
    const items = [...list.children];
    const idx = items.findIndex((li) => li.dataset.stage === key);
    const li = items[idx];
    if (!li) return;
    items.forEach((other, i) => {
      if (i < idx && !other.classList.contains('done')) { other.className = 'done'; other.querySelector('progress').value = 1; }
    });
    li.className = 'active';
    if (fraction !== undefined) li.querySelector('progress').value = fraction;
    else li.querySelector('progress').removeAttribute('value'); // indeterminate
    if (detail !== undefined) li.querySelector('.detail').textContent = detail;
  }

  return {
    /** Empties the list for a new run and returns its tracker. */
    start() {
      section.hidden = false;
      list.replaceChildren(...STAGES.map(([key, label]) => {
        const li = document.createElement('li');
        li.dataset.stage = key;
        li.className = 'pending';
        const name = document.createElement('span'); name.textContent = label;
        const bar = document.createElement('progress'); bar.max = 1; bar.value = 0;
        const detail = document.createElement('span'); detail.className = 'detail';
        li.append(name, bar, detail);
        return li;
      }));
      const seenByStage = {};
      let lastStage = null;
      let stageStart = performance.now();
      return {
        seen: seenByStage,
        report({ stage, done, total, info }) {
          const now = performance.now();
          if (stage !== lastStage) {
            // Close the previous stage's row with the time it took.
            const prev = lastStage && list.querySelector(`li[data-stage="${lastStage}"] .detail`);
            if (prev) prev.textContent = `${prev.textContent ? `${prev.textContent} — ` : ''}${((now - stageStart) / 1000).toFixed(2)} s`;
            lastStage = stage;
            stageStart = now;
          }
          const seen = (seenByStage[stage] ??= { calls: 0, done: 0, total: 0, levels: [] });
          seen.calls++; seen.done = done; seen.total = total;
          if (stage === 'solve' && info && !seen.levels.includes(info.level)) seen.levels.push(info.level);
          if (stage === 'done') return;
          if (stage === LOAD_STAGE) mark(stage, info?.detail, done / total);
          else if (stage === 'inference') mark(stage, `face ${done} of ${total || 6}`, total ? done / total : undefined);
          else if (stage === 'solve') {
            const lv = info && info.levels ? `level ${info.level + 1}/${info.levels}, ` : '';
            const loss = info && Number.isFinite(info.loss) ? `, loss ${info.loss.toPrecision(4)}` : '';
            mark(stage, `${lv}iteration ${done}/${total}${loss}`, total ? done / total : undefined);
          } else mark(stage, total > 1 ? `${done}/${total}` : '', total > 1 ? done / total : undefined);
        },
      };
    },
    /** Every row done (a result arrived). */
    finish() {
      for (const li of list.children) { li.className = 'done'; li.querySelector('progress').value = 1; }
    },
    /** The active rows back to pending (a run failed or was cancelled). */
    stop() {
      for (const li of list.querySelectorAll('li.active')) { li.classList.remove('active'); li.classList.add('pending'); }
    },
  };
}
