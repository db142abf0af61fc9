// The studio's server API: JSON and images, errors as thrown Error with the server's message.

export async function getJSON(url, init) {
  const r = await fetch(url, init);
  const body = await r.json().catch(() => ({ error: `${r.status} ${r.statusText}` }));
  if (!r.ok) throw new Error(body.error || `${r.status} ${r.statusText}`);
  return body;
}

export function postJSON(url, data) {
  return getJSON(url, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(data) });
}

export function query(params) {
  return new URLSearchParams(Object.entries(params).map(([k, v]) => [k, String(v)])).toString();
}

// Loads one <img> from the server, latest request wins: while an image is on its way,
// only the newest request waits, so dragging a slider never queues stale frames.
export class ImageLoader {
  constructor(img, { onLoad, onError }) {
    this.img = img;
    this.onLoad = onLoad;
    this.onError = onError;
    this.want = null;
    this.busy = false;
    this.objectURL = null;
  }

  request(url, meta) {
    this.want = { url, meta, since: performance.now() };
    if (!this.busy) this.next();
  }

  async next() {
    const job = this.want;
    this.want = null;
    if (!job) return;
    this.busy = true;
    this.img.dataset.state = "loading";
    try {
      const r = await fetch(job.url);
      if (!r.ok) {
        const body = await r.json().catch(() => ({ error: `${r.status} ${r.statusText}` }));
        throw new Error(body.error);
      }
      const blob = await r.blob();
      const url = URL.createObjectURL(blob);
      this.img.src = url;
      await this.img.decode();
      if (this.objectURL) URL.revokeObjectURL(this.objectURL);
      this.objectURL = url;
      for (const [k, v] of Object.entries(job.meta)) this.img.dataset[k] = String(v);
      this.img.dataset.state = "ready";
      this.onLoad(job.meta, performance.now() - job.since, r.headers.get("Server-Timing") || "");
    } catch (err) {
      this.img.dataset.state = "error";
      this.onError(err, job.meta);
    } finally {
      this.busy = false;
      if (this.want) this.next();
    }
  }
}
