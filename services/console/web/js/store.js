// @ts-check
/**
 * What the page knows, from the console's events: missions, trails, plans, routes, requests.
 * @module store
 */

/**
 * @typedef {import("./mapview.js").Trail} Trail
 * @typedef {{mission_id: string, vehicle_id: string|null, state: string, reason: string|null,
 *   planner_id: string|null, t_s: number, distance_to_go_m: number|null, disconnected_s: number,
 *   mode: string|null, connected: boolean|null, metrics: Record<string, any>|null,
 *   warnings: string[], error: Record<string, any>|null, has_request: boolean,
 *   origin: {lat_deg: number, lon_deg: number, alt_m?: number}|null, samples: number}} Summary
 * @typedef {{sequence: number, planner_id: string, xy: number[][]}} PlanView
 */

export const TERMINAL = new Set(["completed", "failed", "aborted", "rejected"]);

export class Store {
  constructor() {
    /** @type {Map<string, Summary>} */
    this.missions = new Map();
    /** @type {Map<string, Trail>} */
    this.trails = new Map();
    /** @type {Map<string, {heading: number, seq: number, mode: string}>} */
    this.last = new Map();
    /** @type {Map<string, PlanView>} */
    this.plans = new Map();
    /** @type {Map<string, number[][]|null>} */
    this.routes = new Map();
    /** @type {Map<string, string|null>} */
    this.routeNotes = new Map();
    /** @type {Map<string, any>} mission id -> MissionRequest */
    this.requests = new Map();
  }

  /** @param {string} id @returns {Trail} */
  trail(id) {
    let t = this.trails.get(id);
    if (!t) { t = { t: [], x: [], y: [], c: [] }; this.trails.set(id, t); }
    return t;
  }

  /** Replace a trail with [t, x, y, c] rows. @param {string} id @param {number[][]} rows */
  setTrail(id, rows) {
    const t = { t: rows.map((r) => r[0]), x: rows.map((r) => r[1]), y: rows.map((r) => r[2]),
      c: rows.map((r) => r[3]) };
    this.trails.set(id, t);
  }

  /** @param {Record<string, any>} snap the console's snapshot event */
  loadSnapshot(snap) {
    for (const m of snap.missions) this.missions.set(m.mission_id, m);
    for (const [id, rows] of Object.entries(snap.trails)) this.setTrail(id, rows);
    for (const [id, p] of Object.entries(snap.plans)) this.plans.set(id, p);
  }

  /** A telemetry event. @param {Record<string, any>} ev @returns {boolean} whether it was new */
  telemetry(ev) {
    const id = ev.mission_id;
    const prev = this.last.get(id);
    this.last.set(id, { heading: ev.heading_deg, seq: ev.seq, mode: ev.mode });
    if (ev.mode === "waiting") return true;
    const t = this.trail(id);
    if (t.t.length && ev.t_s <= t.t[t.t.length - 1]) return !!prev;
    t.t.push(ev.t_s); t.x.push(ev.x_m); t.y.push(ev.y_m); t.c.push(ev.connected ? 1 : 0);
    const m = this.missions.get(id);
    if (m && !m.vehicle_id) m.vehicle_id = ev.vehicle_id;
    return true;
  }

  /** @param {Record<string, any>} detail the reply to `select` */
  loadDetail(detail) {
    const id = detail.summary.mission_id;
    this.missions.set(id, detail.summary);
    if (detail.request) this.requests.set(id, detail.request);
    if (detail.trail) this.setTrail(id, detail.trail);
    if (detail.plan) this.plans.set(id, detail.plan);
    this.routes.set(id, detail.route);
    this.routeNotes.set(id, detail.route_note);
  }

  /** @param {string} id */
  forget(id) {
    for (const m of [this.missions, this.trails, this.last, this.plans, this.routes,
      this.requests, this.routeNotes]) m.delete(id);
  }

  /** The newest mission, live ones first. @returns {string|null} */
  newest() {
    const all = [...this.missions.values()];
    const live = all.filter((m) => !TERMINAL.has(m.state));
    const pick = (live.length ? live : all).at(-1);
    return pick ? pick.mission_id : null;
  }
}
