// The export buttons and their downloads. The formats (and their file names and types) are the
// npm core's EXPORT_FORMATS, listed by the worker in its 'ready' message; the worker writes the
// file, the page only saves it as a Blob download.
export function setupExports(store, engine, status) {
  const box = document.querySelector('.exports');

  box.addEventListener('click', async (e) => {
    const button = e.target.closest('button[data-export]');
    if (!button) return;
    if (!store.result?.exportable) { status.show('There is no result to export (run the estimation first).', 'NO_RESULT'); return; }
    button.disabled = true;
    try {
      const { bytes, file, mime } = await engine.exportFile(button.dataset.export);
      const base = (store.panorama?.name ?? 'panorama').replace(/^sample /, '').replace(/\.[^.]+$/, '');
      const url = URL.createObjectURL(new Blob([bytes], { type: mime }));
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
    /** The buttons, one per format the engine writes ([{ kind, label }]). */
    setFormats(formats) {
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
