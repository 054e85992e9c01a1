// @ts-check
/**
 * The map: a canvas in local ENU metres (x East, y North, up on the screen). No tiles: the
 * operating area, stations and zones are the map. Redrawn on the next animation frame after
 * anything changes; the static layer (area, coverage, zones) is cached until the view or the
 * map changes.
 * @module mapview
 */

/**
 * @typedef {{x_m: number, y_m: number}} Point
 * @typedef {{x_m: number, y_m: number, heading_deg: number}} Pose
 * @typedef {{id: string, x_m: number, y_m: number, coverage_radius_m: number}} Station
 * @typedef {{id: string, x_m: number, y_m: number, radius_m: number}} Zone
 * @typedef {{bounds: {x_min_m: number, x_max_m: number, y_min_m: number, y_max_m: number},
 *   origin?: {lat_deg: number, lon_deg: number, alt_m?: number} | null,
 *   base_stations: Station[], no_fly_zones: Zone[]}} MissionMap
 * @typedef {{t: number[], x: number[], y: number[], c: number[]}} Trail
 * @typedef {{id: string, vehicle: string|null, trail: Trail, heading: number|null,
 *   plan: number[][]|null, selected: boolean, live: boolean}} TrackView
 * @typedef {{map: MissionMap|null, safetyRadius: number, start: Pose|null, target: Point|null,
 *   arrivalRadius: number, route: number[][]|null, tracks: TrackView[]}} Scene
 * @typedef {"start"|"target"|null} PickMode
 */

const COLORS = {
  link: "#1f77b4", lost: "#d62728", horizon: "#ff7f0e", route: "#6b6b6b",
  zone: "#d62728", coverage: "#2ca02c", bounds: "#555", start: "#2ca02c", target: "#222",
};

export class MapView {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {() => Scene} scene
   */
  constructor(canvas, scene) {
    this.canvas = canvas;
    this.scene = scene;
    /** @type {CanvasRenderingContext2D} */
    this.ctx = /** @type {CanvasRenderingContext2D} */ (canvas.getContext("2d"));
    this.cx = 500; this.cy = -200; this.scale = 0.5; // metres at the centre; px per metre
    this.w = 1; this.h = 1; // CSS pixels of the canvas (kept by resize())
    this.dpr = window.devicePixelRatio || 1;
    this.dirty = true;
    /** Duration of the last 1000 draws, ms. @type {number[]} */
    this.drawMs = [];
    /** @type {PickMode} */
    this.pick = null;
    /** @type {(mode: "start"|"target", p: Pose) => void} */
    this.onPick = () => {};
    /** @type {(p: Point|null) => void} */
    this.onCursor = () => {};
    /** @type {() => void} */
    this.afterDraw = () => {};
    /** @type {MissionMap|null} */
    this.fitted = null;
    /** @type {HTMLCanvasElement|null} */
    this.staticLayer = null;
    this.staticKey = "";
    /** @type {MissionMap|null} */
    this.staticMap = null;
    /** @type {{x: number, y: number, world: Point, pan: boolean, moved: boolean}|null} */
    this.press = null;
    /** @type {Pose|null} */
    this.dragPose = null;
    this.bindEvents();
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
    const frame = () => {
      if (this.dirty) {
        this.dirty = false;
        const t0 = performance.now();
        this.draw();
        this.drawMs.push(performance.now() - t0);
        if (this.drawMs.length > 1000) this.drawMs.shift();
        this.afterDraw();
      }
      requestAnimationFrame(frame);
    };
    requestAnimationFrame(frame);
  }

  invalidate() { this.dirty = true; }

  resize() {
    const r = this.canvas.getBoundingClientRect();
    this.w = r.width; this.h = r.height;
    this.canvas.width = Math.max(1, Math.round(r.width * this.dpr));
    this.canvas.height = Math.max(1, Math.round(r.height * this.dpr));
    this.invalidate();
  }

  /** Fit the view to a map's operating area. @param {MissionMap} map */
  fit(map) {
    const b = map.bounds;
    const w = Math.max(this.w, 100), h = Math.max(this.h, 100);
    this.cx = (b.x_min_m + b.x_max_m) / 2;
    this.cy = (b.y_min_m + b.y_max_m) / 2;
    this.scale = 0.92 * Math.min(w / (b.x_max_m - b.x_min_m), h / (b.y_max_m - b.y_min_m));
    this.fitted = map;
    this.invalidate();
  }

  /** Screen (CSS px, relative to the canvas) of a world point. @param {number} x @param {number} y */
  toScreen(x, y) {
    return { x: (x - this.cx) * this.scale + this.w / 2, y: (this.cy - y) * this.scale + this.h / 2 };
  }

  /** Viewport (client) coordinates of a world point, for tests and tools. @param {number} x @param {number} y */
  toClient(x, y) {
    const r = this.canvas.getBoundingClientRect();
    const s = this.toScreen(x, y);
    return { x: s.x + r.left, y: s.y + r.top };
  }

  /** World point under a mouse event. @param {MouseEvent} e @returns {Point} */
  toWorld(e) {
    const r = this.canvas.getBoundingClientRect();
    return { x_m: this.cx + (e.clientX - r.left - r.width / 2) / this.scale,
      y_m: this.cy - (e.clientY - r.top - r.height / 2) / this.scale };
  }

  bindEvents() {
    const c = this.canvas;
    c.addEventListener("contextmenu", (e) => e.preventDefault());
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      const before = this.toWorld(e);
      this.scale *= Math.exp(-e.deltaY * 0.0015);
      const after = this.toWorld(e);
      this.cx += before.x_m - after.x_m;
      this.cy += before.y_m - after.y_m;
      this.invalidate();
    }, { passive: false });
    c.addEventListener("mousedown", (e) => {
      const pan = e.button !== 0 || e.shiftKey || this.pick === null;
      this.press = { x: e.clientX, y: e.clientY, world: this.toWorld(e), pan, moved: false };
      if (!pan && this.pick === "start") {
        const prev = this.scene().start;
        this.dragPose = { ...this.press.world, heading_deg: prev ? prev.heading_deg : 0 };
        this.invalidate();
      }
    });
    window.addEventListener("mousemove", (e) => {
      const inside = e.target === c;
      this.onCursor(inside ? this.toWorld(e) : null);
      const p = this.press;
      if (!p) return;
      const dx = e.clientX - p.x, dy = e.clientY - p.y;
      if (Math.hypot(dx, dy) > 4) p.moved = true;
      if (p.pan) {
        this.cx -= dx / this.scale; this.cy += dy / this.scale;
        p.x = e.clientX; p.y = e.clientY;
        this.invalidate();
      } else if (this.dragPose && p.moved) {
        const w = this.toWorld(e);
        this.dragPose.heading_deg = Math.round(
          Math.atan2(w.y_m - p.world.y_m, w.x_m - p.world.x_m) * 180 / Math.PI);
        this.invalidate();
      }
    });
    window.addEventListener("mouseup", (e) => {
      const p = this.press;
      this.press = null;
      if (!p || p.pan || e.button !== 0) return;
      if (this.pick === "start" && this.dragPose) {
        const pose = this.dragPose;
        this.dragPose = null;
        this.onPick("start", { x_m: round(pose.x_m), y_m: round(pose.y_m), heading_deg: pose.heading_deg });
      } else if (this.pick === "target") {
        this.onPick("target", { x_m: round(p.world.x_m), y_m: round(p.world.y_m), heading_deg: 0 });
      }
      this.invalidate();
    });
  }

  draw() {
    const ctx = this.ctx;
    const sc = this.scene();
    const W = this.canvas.width, H = this.canvas.height;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.clearRect(0, 0, W, H);
    if (sc.map) {
      if (this.fitted !== sc.map) this.fit(sc.map);
      ctx.drawImage(this.staticCanvas(sc), 0, 0);
    }
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    if (sc.route) this.polyline(sc.route, COLORS.route, 2, [2, 4]);
    for (const tr of sc.tracks) this.drawTrack(tr);
    if (sc.target) this.drawTarget(sc.target, sc.arrivalRadius);
    const start = this.dragPose || sc.start;
    if (start) this.drawStart(start);
  }

  /** The area, coverage and zones, cached per view and map. @param {Scene} sc */
  staticCanvas(sc) {
    const key = [this.cx, this.cy, this.scale, this.canvas.width, this.canvas.height,
      sc.safetyRadius].join(",");
    if (this.staticLayer && this.staticKey === key && this.staticMap === sc.map) return this.staticLayer;
    const layer = this.staticLayer || document.createElement("canvas");
    layer.width = this.canvas.width; layer.height = this.canvas.height;
    const ctx = /** @type {CanvasRenderingContext2D} */ (layer.getContext("2d"));
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.clearRect(0, 0, layer.width, layer.height);
    const map = /** @type {MissionMap} */ (sc.map);
    const b = map.bounds;
    const p0 = this.toScreen(b.x_min_m, b.y_max_m), p1 = this.toScreen(b.x_max_m, b.y_min_m);
    ctx.fillStyle = "#fbfbf8";
    ctx.fillRect(p0.x, p0.y, p1.x - p0.x, p1.y - p0.y);
    this.grid(ctx, b);
    ctx.strokeStyle = COLORS.bounds; ctx.lineWidth = 1.5; ctx.setLineDash([]);
    ctx.strokeRect(p0.x, p0.y, p1.x - p0.x, p1.y - p0.y);
    ctx.fillStyle = "rgba(44, 160, 44, 0.12)"; ctx.strokeStyle = "rgba(44, 160, 44, 0.7)";
    ctx.lineWidth = 1;
    for (const s of map.base_stations) {
      const c = this.toScreen(s.x_m, s.y_m);
      ctx.beginPath(); ctx.arc(c.x, c.y, s.coverage_radius_m * this.scale, 0, 2 * Math.PI);
      ctx.fill(); ctx.stroke();
      ctx.fillStyle = "rgba(44, 160, 44, 0.9)";
      ctx.fillRect(c.x - 2, c.y - 2, 4, 4);
      ctx.fillStyle = "rgba(44, 160, 44, 0.12)";
    }
    for (const z of map.no_fly_zones) {
      const c = this.toScreen(z.x_m, z.y_m);
      ctx.beginPath(); ctx.arc(c.x, c.y, z.radius_m * this.scale, 0, 2 * Math.PI);
      ctx.fillStyle = "rgba(214, 39, 40, 0.35)"; ctx.fill();
      ctx.beginPath(); ctx.arc(c.x, c.y, (z.radius_m + sc.safetyRadius) * this.scale, 0, 2 * Math.PI);
      ctx.strokeStyle = COLORS.zone; ctx.setLineDash([3, 3]); ctx.lineWidth = 1; ctx.stroke();
      ctx.setLineDash([]);
    }
    this.staticLayer = layer; this.staticKey = key; this.staticMap = sc.map;
    return layer;
  }

  /** 100 m grid with labels. @param {CanvasRenderingContext2D} ctx @param {MissionMap["bounds"]} b */
  grid(ctx, b) {
    const span = Math.max(b.x_max_m - b.x_min_m, b.y_max_m - b.y_min_m);
    const step = span > 4000 ? 1000 : span > 1500 ? 250 : 100;
    ctx.strokeStyle = "#ecece6"; ctx.lineWidth = 1; ctx.fillStyle = "#999";
    ctx.font = "10px system-ui, sans-serif";
    for (let x = Math.ceil(b.x_min_m / step) * step; x <= b.x_max_m; x += step) {
      const a = this.toScreen(x, b.y_min_m), c = this.toScreen(x, b.y_max_m);
      ctx.beginPath(); ctx.moveTo(a.x, a.y); ctx.lineTo(c.x, c.y); ctx.stroke();
      ctx.fillText(`${x}`, a.x + 2, a.y - 3);
    }
    for (let y = Math.ceil(b.y_min_m / step) * step; y <= b.y_max_m; y += step) {
      const a = this.toScreen(b.x_min_m, y), c = this.toScreen(b.x_max_m, y);
      ctx.beginPath(); ctx.moveTo(a.x, a.y); ctx.lineTo(c.x, c.y); ctx.stroke();
      ctx.fillText(`${y}`, a.x + 2, a.y - 3);
    }
  }

  /** @param {number[][]} xy @param {string} color @param {number} width @param {number[]} dash */
  polyline(xy, color, width, dash) {
    if (xy.length < 2) return;
    const ctx = this.ctx;
    ctx.beginPath();
    let last = this.toScreen(xy[0][0], xy[0][1]);
    ctx.moveTo(last.x, last.y);
    for (let i = 1; i < xy.length; i++) {
      const s = this.toScreen(xy[i][0], xy[i][1]);
      if (i < xy.length - 1 && Math.abs(s.x - last.x) + Math.abs(s.y - last.y) < 1) continue;
      ctx.lineTo(s.x, s.y);
      last = s;
    }
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash); ctx.stroke();
    ctx.setLineDash([]);
  }

  /** A trail coloured by link state, the horizon and the aircraft. @param {TrackView} tr */
  drawTrack(tr) {
    const ctx = this.ctx;
    const { x, y, c } = tr.trail;
    const n = x.length;
    const alpha = tr.selected || tr.live ? 1 : 0.45;
    ctx.globalAlpha = alpha;
    let i = 0;
    while (i < n - 1) {
      let j = i;
      while (j + 1 < n && c[j + 1] === c[i]) j++;
      const end = Math.min(j + 1, n - 1); // overlap one sample so the runs join
      ctx.beginPath();
      let last = this.toScreen(x[i], y[i]);
      ctx.moveTo(last.x, last.y);
      for (let k = i + 1; k <= end; k++) {
        const s = this.toScreen(x[k], y[k]);
        if (k < end && Math.abs(s.x - last.x) + Math.abs(s.y - last.y) < 0.75) continue;
        ctx.lineTo(s.x, s.y);
        last = s;
      }
      ctx.strokeStyle = c[i] ? COLORS.link : COLORS.lost;
      ctx.lineWidth = tr.selected ? 2.5 : 1.5;
      ctx.setLineDash(c[i] ? [] : [6, 4]);
      ctx.stroke();
      i = j + 1;
    }
    ctx.setLineDash([]);
    if (tr.plan && tr.live) this.polyline(tr.plan, COLORS.horizon, tr.selected ? 2.5 : 1.5, []);
    if (n > 0 && tr.heading !== null) {
      const p = this.toScreen(x[n - 1], y[n - 1]);
      const h = -tr.heading * Math.PI / 180; // screen y is down
      ctx.save();
      ctx.translate(p.x, p.y); ctx.rotate(h);
      ctx.beginPath(); ctx.moveTo(11, 0); ctx.lineTo(-7, 6); ctx.lineTo(-3, 0); ctx.lineTo(-7, -6);
      ctx.closePath();
      ctx.fillStyle = tr.live ? "#123" : "#777"; ctx.fill();
      ctx.restore();
      ctx.fillStyle = "#123"; ctx.font = "11px system-ui, sans-serif";
      ctx.fillText(tr.vehicle || tr.id, p.x + 9, p.y - 8);
    }
    ctx.globalAlpha = 1;
  }

  /** @param {Pose} s */
  drawStart(s) {
    const ctx = this.ctx;
    const p = this.toScreen(s.x_m, s.y_m);
    const h = -s.heading_deg * Math.PI / 180;
    ctx.beginPath(); ctx.arc(p.x, p.y, 6, 0, 2 * Math.PI);
    ctx.fillStyle = COLORS.start; ctx.fill();
    ctx.beginPath(); ctx.moveTo(p.x, p.y); ctx.lineTo(p.x + 26 * Math.cos(h), p.y + 26 * Math.sin(h));
    ctx.strokeStyle = COLORS.start; ctx.lineWidth = 2.5; ctx.stroke();
    ctx.fillStyle = "#145214"; ctx.font = "11px system-ui, sans-serif";
    ctx.fillText(`start ${s.heading_deg}°`, p.x + 8, p.y + 16);
  }

  /** @param {Point} t @param {number} radius */
  drawTarget(t, radius) {
    const ctx = this.ctx;
    const p = this.toScreen(t.x_m, t.y_m);
    ctx.beginPath(); ctx.arc(p.x, p.y, Math.max(radius * this.scale, 5), 0, 2 * Math.PI);
    ctx.strokeStyle = COLORS.target; ctx.lineWidth = 2; ctx.stroke();
    ctx.beginPath(); ctx.moveTo(p.x - 9, p.y); ctx.lineTo(p.x + 9, p.y);
    ctx.moveTo(p.x, p.y - 9); ctx.lineTo(p.x, p.y + 9); ctx.lineWidth = 1.5; ctx.stroke();
    ctx.fillStyle = COLORS.target; ctx.font = "11px system-ui, sans-serif";
    ctx.fillText("target", p.x + 8, p.y - 8);
  }
}

/** @param {number} v */
function round(v) { return Math.round(v * 10) / 10; }
