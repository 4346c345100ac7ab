// The inspector's API (spheremap-web, web/inspector.h): every call carries the page's token.

// A map of at most this many spheres is drawn whole: its graph fetched in one request at start
// (main.js) and shown at the spheres level of detail (mapview.js).
export const SPHERE_BUDGET = 30000;

// The box of a map's info bounds (1 m margin), as the API's box parameter takes it.
export function mapBox(info) {
  const b = info.bounds;
  if (!b) return { x0: -1, y0: -1, x1: 1, y1: 1 };
  return { x0: b.min[0] - 1, y0: b.min[1] - 1, x1: b.max[0] + 1, y1: b.max[1] + 1 };
}
export class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

export class Api {
  constructor(token) {
    this.token = token || '';
  }

  headers() {
    return this.token ? { Authorization: `Bearer ${this.token}` } : {};
  }

  async fetch(path) {
    const r = await fetch(path, { headers: this.headers() });
    if (!r.ok) {
      let code = String(r.status);
      let message = r.statusText;
      try {
        const j = await r.json();
        code = j.code || code;
        message = j.error || message;
      } catch (_) { /* not JSON */ }
      throw new ApiError(r.status, code, message);
    }
    return r;
  }

  async json(path) {
    return (await this.fetch(path)).json();
  }

  async bytes(path) {
    const r = await this.fetch(path);
    return { buffer: await r.arrayBuffer(), headers: r.headers };
  }

  // An image as an object URL (an <img> cannot send the token itself).
  async imageUrl(path) {
    const r = await this.fetch(path);
    return { url: URL.createObjectURL(await r.blob()), headers: r.headers };
  }

  static box(b) {
    return `${b.x0.toFixed(3)},${b.y0.toFixed(3)},${b.x1.toFixed(3)},${b.y1.toFixed(3)}`;
  }
}
