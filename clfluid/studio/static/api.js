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

// Requests where the latest wins: while one is on its way only the newest waits, so
// dragging a slider never queues stale frames. Subclasses say what a request does
// (load(job)); onResult / onError hear of each request that was made.
class Latest {
  constructor({ onResult, onError }) {
    this.onResult = onResult;
    this.onError = onError;
    this.want = null;
    this.busy = false;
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
    try {
      await this.load(job);
    } catch (err) {
      this.onError(err, job.meta);
    } finally {
      this.busy = false;
      if (this.want) this.next();
    }
  }
}

// JSON: onResult(body, meta).
export class LatestJSON extends Latest {
  async load(job) {
    this.onResult(await getJSON(job.url), job.meta);
  }
}

// One <img>: onResult(meta, ms from the request to the decoded image, Server-Timing);
// the image's dataset gets the request's meta and state (loading, ready, error).
export class ImageLoader extends Latest {
  constructor(img, handlers) {
    super(handlers);
    this.img = img;
    this.objectURL = null;
  }

  async load(job) {
    this.img.dataset.state = "loading";
    try {
      const r = await fetch(job.url);
      if (!r.ok) {
        const body = await r.json().catch(() => ({ error: `${r.status} ${r.statusText}` }));
        throw new Error(body.error);
      }
      const url = URL.createObjectURL(await r.blob());
      this.img.src = url;
      await this.img.decode();
      if (this.objectURL) URL.revokeObjectURL(this.objectURL);
      this.objectURL = url;
      for (const [k, v] of Object.entries(job.meta)) this.img.dataset[k] = String(v);
      this.img.dataset.state = "ready";
      this.onResult(job.meta, performance.now() - job.since, r.headers.get("Server-Timing") || "");
    } catch (err) {
      this.img.dataset.state = "error";
      throw err;
    }
  }
}
