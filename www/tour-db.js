// The tour's storage: IndexedDB (database 'rpg360-tour'), so that a reload, a crash or a closed
// tab loses nothing. Files are stored as Blobs, which the browser keeps on disk, so a tour of a
// thousand panoramas does not sit in memory.
//   items   { id, order, name, status, error, settings, modelKey, modelSha256, added, finished,
//             seconds, summary, files: [{ name, size, crc32, mime }] }   (keyPath id)
//             status: 'queued' | 'running' | 'done' | 'failed' | 'cancelled'
//   files   key `${itemId}/${name}` → Blob: the panorama ('input'), and per finished item its
//           exports, thumbnails, the working-size depth (depth.f32) and texture (texture.jpg)
//   models  key → { name, blob }: a model file the user chose for queued items (one copy each)
const DB_NAME = 'rpg360-tour';
const DB_VERSION = 1;

const request = (r) => new Promise((resolve, reject) => {
  r.onsuccess = () => resolve(r.result);
  r.onerror = () => reject(r.error ?? new Error('IndexedDB request failed'));
});

const done = (tx) => new Promise((resolve, reject) => {
  tx.oncomplete = () => resolve();
  tx.onerror = () => reject(tx.error ?? new Error('IndexedDB transaction failed'));
  tx.onabort = () => reject(tx.error ?? new Error('IndexedDB transaction aborted (is the disk full?)'));
});

/** Opens the tour database; rejects with a message a person understands where there is none. */
export async function openTourDb() {
  if (!globalThis.indexedDB) throw new Error('this browser has no IndexedDB (private mode?), so a tour cannot be kept');
  const open = indexedDB.open(DB_NAME, DB_VERSION);
  open.onupgradeneeded = () => {
    const db = open.result;
    if (!db.objectStoreNames.contains('items')) db.createObjectStore('items', { keyPath: 'id' });
    if (!db.objectStoreNames.contains('files')) db.createObjectStore('files');
    if (!db.objectStoreNames.contains('models')) db.createObjectStore('models');
  };
  const db = await request(open);
  return new TourDb(db);
}

export class TourDb {
  constructor(db) { this.db = db; }

  /** Every item, in queue order. */
  async items() {
    const tx = this.db.transaction('items', 'readonly');
    const all = await request(tx.objectStore('items').getAll());
    return all.sort((a, b) => a.order - b.order);
  }

  async putItem(item) {
    const tx = this.db.transaction('items', 'readwrite');
    tx.objectStore('items').put(item);
    await done(tx);
  }

  /**
   * Stores an item and its files in one transaction: a finished item and its results appear
   * together or not at all. `files`: [{ name, blob }].
   */
  async putItemWithFiles(item, files) {
    const tx = this.db.transaction(['items', 'files'], 'readwrite');
    for (const f of files) tx.objectStore('files').put(f.blob, `${item.id}/${f.name}`);
    tx.objectStore('items').put(item);
    await done(tx);
  }

  /** The Blob of an item's file, or null. */
  async file(itemId, name) {
    const tx = this.db.transaction('files', 'readonly');
    return (await request(tx.objectStore('files').get(`${itemId}/${name}`))) ?? null;
  }

  /** Deletes an item and every file of it. */
  async deleteItem(id) {
    const tx = this.db.transaction(['items', 'files'], 'readwrite');
    tx.objectStore('items').delete(id);
    tx.objectStore('files').delete(IDBKeyRange.bound(`${id}/`, `${id}/\uffff`));
    await done(tx);
  }

  /** Deletes an item's result files (all but the input), before a retry. */
  async deleteResults(id) {
    const tx = this.db.transaction('files', 'readwrite');
    const store = tx.objectStore('files');
    const keys = await request(store.getAllKeys(IDBKeyRange.bound(`${id}/`, `${id}/\uffff`)));
    for (const k of keys) if (k !== `${id}/input`) store.delete(k);
    await done(tx);
  }

  async putModel(key, name, blob) {
    const tx = this.db.transaction('models', 'readwrite');
    tx.objectStore('models').put({ name, blob }, key);
    await done(tx);
  }

  async model(key) {
    const tx = this.db.transaction('models', 'readonly');
    return (await request(tx.objectStore('models').get(key))) ?? null;
  }

  /** Drops the models no remaining item refers to. */
  async pruneModels(keysInUse) {
    const tx = this.db.transaction('models', 'readwrite');
    const store = tx.objectStore('models');
    for (const k of await request(store.getAllKeys())) if (!keysInUse.has(k)) store.delete(k);
    await done(tx);
  }
}

/** { usage, quota } in bytes for this site (null where the browser does not say). */
export async function storageEstimate() {
  try {
    const e = await navigator.storage?.estimate?.();
    return e ? { usage: e.usage ?? 0, quota: e.quota ?? 0 } : null;
  } catch {
    return null;
  }
}
