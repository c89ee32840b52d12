// The export buttons and their downloads. The formats (and their file names and types) are the
// npm core's EXPORT_FORMATS, listed by the worker in its 'ready' message; the worker writes the
// file, the page only saves it as a Blob download.
export function setupExports(store, engine, status) {
  const box = document.querySelector('.exports');
  let formats = [];

  box.addEventListener('click', async (e) => {
    const button = e.target.closest('button[data-export]');
    if (!button) return;
    const tourItem = store.result?.tour;
    if (!store.result?.exportable && !tourItem) { status.show('There is no result to export (run the estimation first).', 'NO_RESULT'); return; }
    button.disabled = true;
    try {
      let blob, file;
      if (tourItem) {
        // A tour item's exports were written when it finished and are stored with it.
        const format = formats.find((f) => f.kind === button.dataset.export);
        file = format.file;
        blob = await tourItem.file(file);
        if (!blob) {
          const kept = tourItem.files.map((f) => f.name).filter((n) => formats.some((x) => x.file === n)).join(', ');
          status.show(`${format.label} is not kept for tour items (each keeps ${kept}; the tour's zip has them all). Run the panorama on its own for this one.`, 'NO_RESULT');
          return;
        }
      } else {
        const r = await engine.exportFile(button.dataset.export);
        file = r.file;
        blob = new Blob([r.bytes], { type: r.mime });
      }
      const base = (tourItem?.name ?? store.panorama?.name ?? 'panorama').replace(/^.*\//, '').replace(/^sample /, '').replace(/\.[^.]+$/, '');
      const url = URL.createObjectURL(blob);
      const a = document.createElement('a');
      a.href = url;
      a.download = `${base}-${file}`;
      document.body.append(a);
      a.click();
      a.remove();
      setTimeout(() => URL.revokeObjectURL(url), 60_000);
    } catch (err) {
      status.show(`Export failed: ${err.message}`, 'EXPORT');
    } finally {
      button.disabled = false;
    }
  });

  return {
    /** The buttons, one per format the engine writes ([{ kind, label, file }]). */
    setFormats(list) {
      formats = list;
      box.replaceChildren(...formats.map(({ kind, label }) => {
        const b = document.createElement('button');
        b.type = 'button';
        b.dataset.export = kind;
        b.textContent = label;
        return b;
      }));
    },
  };
}
