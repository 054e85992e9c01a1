// @ts-check
/**
 * The console page: wires the link, the store, the map and the panels. `window.skytether`
 * exposes them for tools and tests (world -> client coordinates, the draw log with `?bench`).
 * @module main
 */

import { enuToWgs84, formatLatLon, sameFrame } from "./geo.js";
import { Link } from "./link.js";
import { MapView } from "./mapview.js";
import { MissionForm } from "./form.js";
import { MissionPanel, addLog } from "./panels.js";
import { Store, TERMINAL } from "./store.js";

/**
 * @typedef {import("./mapview.js").Scene} Scene
 * @typedef {import("./mapview.js").TrackView} TrackView
 */

/** @param {string} id */
const $ = (id) => /** @type {HTMLElement} */ (document.getElementById(id));

const bench = new URLSearchParams(location.search).has("bench");
/** Telemetry samples received since the last frame: [vehicle, seq, epoch ms received]. */
const undrawn = /** @type {[string, number, number][]} */ ([]);
/** [vehicle, seq, epoch ms drawn, epoch ms received] per sample; with ?bench only. */
const drawLog = /** @type {[string, number, number, number][]} */ ([]);

const store = new Store();
/** @type {"missions"|"new"} */
let tab = "missions";
let userChoseTab = false;

const scheme = location.protocol === "https:" ? "wss" : "ws";
const link = new Link(`${scheme}://${location.host}/ws`, onEvent, (state) => {
  const el = $("conn");
  el.dataset.state = state;
  el.textContent = state === "open" ? "connected" : state === "closed" ? "disconnected: retrying" : "connecting…";
});

const form = new MissionForm(link, (reply) => {
  const id = reply.result.mission_id;
  setTab("missions");
  select(id);
}, () => view.invalidate());

const panel = new MissionPanel(store, (id) => select(id), async (id) => {
  const reply = await link.request({ type: "abort", mission_id: id });
  if (!reply.ok && reply.error) addLog({ level: "error", message: `abort ${id}: ${reply.error.code}: ${reply.error.message}`, wall_s: Date.now() / 1000 });
});

const view = new MapView(/** @type {HTMLCanvasElement} */ ($("map")), scene);
view.onPick = (/** @type {"start"|"target"} */ mode, /** @type {import("./mapview.js").Pose} */ p) =>
  form.picked(mode, p);
view.onCursor = (/** @type {import("./mapview.js").Point|null} */ p) => {
  if (!p) { $("cursor").textContent = ""; return; }
  const origin = scene().map?.origin;
  const geo = origin ? ` · ${formatLatLon(enuToWgs84(p.x_m, p.y_m, origin))}` : "";
  $("cursor").textContent = `x ${p.x_m.toFixed(1)} m, y ${p.y_m.toFixed(1)} m${geo}`;
};
view.afterDraw = () => {
  if (!bench || !undrawn.length) return;
  const now = performance.timeOrigin + performance.now();
  for (const [v, seq, recv] of undrawn) drawLog.push([v, seq, now, recv]);
  undrawn.length = 0;
  if (drawLog.length > 500_000) drawLog.splice(0, 100_000);
};
$("fit").addEventListener("click", () => { const m = scene().map; if (m) view.fit(m); });

for (const b of document.querySelectorAll("#tabs button")) {
  b.addEventListener("click", () => {
    userChoseTab = true;
    setTab(/** @type {"missions"|"new"} */ (/** @type {HTMLElement} */ (b).dataset.tab));
  });
}
document.querySelector('[data-goto="new"]')?.addEventListener("click", (e) => {
  e.preventDefault(); userChoseTab = true; setTab("new");
});

/** @param {"missions"|"new"} name */
function setTab(name) {
  tab = name;
  for (const b of document.querySelectorAll("#tabs button")) {
    b.classList.toggle("active", /** @type {HTMLElement} */ (b).dataset.tab === name);
  }
  $("tab-missions").hidden = name !== "missions";
  $("tab-new").hidden = name !== "new";
  view.pick = name === "new" ? form.pickMode : null;
  if (name === "new" && !form.map) form.loadSeed(Number(/** @type {HTMLInputElement} */ ($("seed")).value));
  view.invalidate();
}

/** @param {string|null} id */
async function select(id) {
  panel.select(id);
  view.invalidate();
  if (!id) return;
  const reply = await link.request({ type: "select", mission_id: id });
  if (reply.ok) {
    store.loadDetail(reply.result);
    panel.select(id);
    view.invalidate();
  }
}

/** What the map shows now. @returns {Scene} */
function scene() {
  const planning = tab === "new";
  const sel = panel.selected;
  const req = sel ? store.requests.get(sel) : undefined;
  const map = planning ? form.map : req ? req.map : null;
  const origin = map ? map.origin : undefined;
  /** @type {TrackView[]} */
  const tracks = [];
  for (const [id, m] of store.missions) {
    const live = !TERMINAL.has(m.state);
    const isSel = id === sel && !planning;
    if (!live && !isSel) continue;
    if (map && !sameFrame(m.origin, origin)) continue;
    const trail = store.trails.get(id);
    if (!trail) continue;
    const last = store.last.get(id);
    tracks.push({ id, vehicle: m.vehicle_id, trail, heading: last ? last.heading : null,
      plan: store.plans.get(id)?.xy ?? null, selected: isSel, live });
  }
  tracks.sort((a, b) => Number(a.selected) - Number(b.selected));
  const source = planning ? form.base : req;
  $("map-title").textContent = planning ? "new mission" : sel ? sel : "";
  $("map-hint").textContent = planning
    ? (form.pickMode === "start" ? "press at the start, drag for the heading" : "click the target")
    : "";
  view.pick = planning ? form.pickMode : null;
  return {
    map,
    safetyRadius: source?.vehicle?.safety_radius_m ?? 5,
    arrivalRadius: source?.planner?.arrival_radius_m ?? 15,
    start: planning ? form.start : req ? req.start : null,
    target: planning ? form.target : req ? req.target : null,
    route: !planning && sel ? store.routes.get(sel) ?? null : null,
    tracks,
  };
}

/** @param {Record<string, any>} ev */
function onEvent(ev) {
  switch (ev.type) {
    case "hello":
      form.maxUpload = ev.max_upload_bytes;
      $("foxglove").textContent = ev.foxglove ? `Foxglove: ${ev.foxglove}` : "";
      break;
    case "snapshot":
      store.loadSnapshot(ev);
      for (const m of store.missions.values()) panel.update(m);
      if (!panel.selected) {
        const newest = store.newest();
        if (newest) select(newest); else if (!userChoseTab) setTab("new");
      } else {
        select(panel.selected);
      }
      break;
    case "mission": {
      const m = ev.mission;
      const had = store.missions.get(m.mission_id);
      store.missions.set(m.mission_id, m);
      panel.update(m);
      if (m.has_request && !store.requests.has(m.mission_id) && m.mission_id === panel.selected) {
        select(m.mission_id);
      }
      if (!had && !form.touched && !userChoseTab && !TERMINAL.has(m.state)) {
        setTab("missions");
        select(m.mission_id);
      } else if (!panel.selected) {
        select(m.mission_id);
      }
      break;
    }
    case "telemetry":
      if (store.telemetry(ev) && bench) {
        undrawn.push([ev.vehicle_id, ev.seq, performance.timeOrigin + performance.now()]);
      }
      break;
    case "plan":
      store.plans.set(ev.mission_id, /** @type {any} */ (ev));
      break;
    case "route":
      store.routes.set(ev.mission_id, ev.xy);
      store.routeNotes.set(ev.mission_id, ev.note);
      break;
    case "log":
      addLog(/** @type {any} */ (ev));
      break;
    case "forget":
      store.forget(ev.mission_id);
      panel.remove(ev.mission_id);
      break;
    default:
      break;
  }
  view.invalidate();
}

// @ts-ignore: the page's handle for tools and tests
window.skytether = { store, view, form, panel, link, drawLog, select, setTab };
