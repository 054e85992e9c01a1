// @ts-check
/**
 * The mission list, the selected mission's details (metrics, abort, export) and the log.
 * @module panels
 */

import { TERMINAL } from "./store.js";

/**
 * @typedef {import("./store.js").Summary} Summary
 * @typedef {import("./store.js").Store} Store
 */

/** @param {string} id */
const $ = (id) => /** @type {HTMLElement} */ (document.getElementById(id));

/** @param {number|null|undefined} v @param {number} digits */
function fmt(v, digits) { return v === null || v === undefined ? "–" : v.toFixed(digits); }

/** Rows of the metrics panel: key, label, digits (null: not a number), unit. */
export const METRIC_ROWS = /** @type {const} */ ([
  ["reached", "reached", null, ""],
  ["flight_time_s", "flight time", 2, "s"],
  ["disconnection_time_s", "disconnection time", 2, "s"],
  ["longest_outage_s", "longest outage", 2, "s"],
  ["path_length_m", "path length", 1, "m"],
  ["min_nfz_clearance_m", "min no-fly clearance", 2, "m"],
  ["nfz_incursions", "no-fly incursions", null, ""],
  ["outside_area_s", "outside the area", 2, "s"],
  ["solves", "solves", null, ""],
  ["fallbacks", "fallbacks", null, ""],
]);

export class MissionPanel {
  /**
   * @param {Store} store
   * @param {(id: string) => void} onSelect
   * @param {(id: string) => void} onAbort
   */
  constructor(store, onSelect, onAbort) {
    this.store = store;
    this.onSelect = onSelect;
    /** @type {string|null} */
    this.selected = null;
    /** @type {Map<string, HTMLTableRowElement>} */
    this.rows = new Map();
    $("abort").addEventListener("click", () => this.selected && onAbort(this.selected));
    $("export-plan").addEventListener("click", () => this.selected && download(this.selected, "plan"));
    $("export-wpl").addEventListener("click", () => this.selected && download(this.selected, "wpl"));
  }

  /** @param {Summary} m */
  update(m) {
    let row = this.rows.get(m.mission_id);
    if (!row) {
      row = document.createElement("tr");
      row.dataset.mission = m.mission_id;
      for (const cls of ["id", "state", "planner", "t num", "togo num", "outage num"]) {
        const td = document.createElement("td");
        td.className = cls;
        row.append(td);
      }
      row.addEventListener("click", () => this.onSelect(m.mission_id));
      $("missions").querySelector("tbody")?.prepend(row);
      this.rows.set(m.mission_id, row);
      $("no-missions").hidden = true;
    }
    const cells = row.children;
    cells[0].textContent = m.mission_id;
    cells[1].textContent = m.state;
    cells[1].className = `state state-${m.state}`;
    row.dataset.state = m.state;
    cells[2].textContent = m.planner_id || "–";
    cells[3].textContent = fmt(m.t_s, 1);
    cells[4].textContent = fmt(m.distance_to_go_m, 0);
    cells[5].textContent = fmt(m.disconnected_s, 1);
    if (m.mission_id === this.selected) this.detail(m);
  }

  /** @param {string} id */
  remove(id) {
    this.rows.get(id)?.remove();
    this.rows.delete(id);
    if (this.selected === id) this.select(null);
  }

  /** @param {string|null} id */
  select(id) {
    this.selected = id;
    for (const [mid, row] of this.rows) row.classList.toggle("selected", mid === id);
    const m = id ? this.store.missions.get(id) : undefined;
    $("detail").hidden = !m;
    if (m) this.detail(m);
  }

  /** @param {Summary} m */
  detail(m) {
    $("detail-title").textContent = `${m.mission_id}${m.vehicle_id ? ` · ${m.vehicle_id}` : ""}`;
    const reason = m.reason ? ` (${m.reason})` : "";
    const err = m.error ? ` · ${m.error.code}${m.error.field ? ` [${m.error.field}]` : ""}` : "";
    const note = this.store.routeNotes.get(m.mission_id);
    $("detail-state").textContent = `${m.state}${reason}${err}` +
      (m.planner_id ? ` · planner ${m.planner_id}` : "") + (note ? ` · ${note}` : "");
    $("detail").dataset.state = m.state;
    const done = TERMINAL.has(m.state);
    /** @type {HTMLButtonElement} */ ($("abort")).disabled = done;
    /** @type {HTMLButtonElement} */ ($("export-plan")).disabled = !done || m.state === "rejected";
    /** @type {HTMLButtonElement} */ ($("export-wpl")).disabled = !done || m.state === "rejected";
    const dl = $("metrics");
    dl.textContent = "";
    const rows = m.metrics
      ? METRIC_ROWS.map(([key, label, digits, unit]) => {
        const v = /** @type {Record<string, any>} */ (m.metrics)[key];
        const text = v === null || v === undefined ? "n/a"
          : digits === null ? String(v) : `${Number(v).toFixed(digits)} ${unit}`;
        return [key, label, text, v];
      })
      : [["t_s", "time", `${fmt(m.t_s, 1)} s`, m.t_s],
        ["distance_to_go_m", "distance to go", `${fmt(m.distance_to_go_m, 0)} m`, m.distance_to_go_m],
        ["disconnected_s", "no link so far", `${fmt(m.disconnected_s, 1)} s`, m.disconnected_s]];
    dl.dataset.final = m.metrics ? "true" : "false";
    for (const [key, label, text, v] of rows) {
      const dt = document.createElement("dt");
      dt.textContent = label;
      const dd = document.createElement("dd");
      dd.textContent = text;
      dd.dataset.key = key;
      dd.dataset.value = JSON.stringify(v ?? null);
      dl.append(dt, dd);
    }
  }
}

/** Fetch an export and hand it to the browser as a download, or log why not.
 * @param {string} id @param {"plan"|"wpl"} fmt */
async function download(id, fmt) {
  const resp = await fetch(`/api/missions/${encodeURIComponent(id)}/export.${fmt}`);
  if (!resp.ok) {
    const err = await resp.json();
    addLog({ level: "error", message: `export of ${id}: ${err.code}: ${err.message}`, wall_s: Date.now() / 1000 });
    return;
  }
  const blob = await resp.blob();
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = fmt === "plan" ? `${id}.plan` : `${id}.waypoints`;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10_000);
  addLog({ level: "info", message: `exported ${a.download}`, wall_s: Date.now() / 1000 });
}

const LOG_LIMIT = 500;

/** @param {{level: string, message: string, wall_s: number}} ev */
export function addLog(ev) {
  const li = document.createElement("li");
  li.className = ev.level;
  const t = new Date(ev.wall_s * 1000).toLocaleTimeString([], { hour12: false });
  li.textContent = `${t} ${ev.message}`;
  const log = $("log");
  log.prepend(li);
  while (log.children.length > LOG_LIMIT) log.lastElementChild?.remove();
}
