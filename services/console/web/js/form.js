// @ts-check
/**
 * The new-mission form: map, start (drag for the heading) and target on the map, weights
 * (slider or AHP judgment), wind and max_outage_s. The request is validated by the console
 * (the bus's own schema) after every change, and the problems are shown at their fields.
 * @module form
 */

/**
 * @typedef {import("./link.js").Link} Link
 * @typedef {import("./link.js").Reply} Reply
 * @typedef {import("./link.js").FieldProblem} FieldProblem
 * @typedef {import("./mapview.js").MissionMap} MissionMap
 * @typedef {import("./mapview.js").Pose} Pose
 * @typedef {import("./mapview.js").Point} Point
 */

/** @param {string} id */
const $ = (id) => /** @type {HTMLInputElement} */ (document.getElementById(id));

function freshIds() {
  const tag = Date.now().toString(36);
  $("mission-id").value = `m-${tag}`;
  $("vehicle-id").value = `uav-${tag}`;
}

export class MissionForm {
  /**
   * @param {Link} link
   * @param {(reply: Reply) => void} onAccepted
   * @param {() => void} onChange redraw the map
   */
  constructor(link, onAccepted, onChange) {
    this.link = link;
    this.onAccepted = onAccepted;
    this.onChange = onChange;
    /** @type {MissionMap|null} */
    this.map = null;
    /** @type {Record<string, any>|null} an uploaded MissionRequest: settings kept */
    this.base = null;
    /** @type {Pose|null} */
    this.start = null;
    /** @type {Point|null} */
    this.target = null;
    /** @type {"start"|"target"} */
    this.pickMode = "start";
    this.touched = false;
    this.maxUpload = 1 << 20;
    /** @type {number|undefined} */
    this.timer = undefined;
    this.validations = 0;
    freshIds();
    this.bind();
    this.showWeights();
  }

  bind() {
    $("load-seed").addEventListener("click", () => this.loadSeed(Number($("seed").value)));
    $("upload").addEventListener("change", () => this.upload());
    $("pick-start").addEventListener("click", () => this.setPick("start"));
    $("pick-target").addEventListener("click", () => this.setPick("target"));
    for (const el of document.querySelectorAll("#new-mission input, #new-mission select")) {
      if (el.id === "upload" || el.id === "seed") continue;
      el.addEventListener("input", () => { this.touched = true; this.showWeights(); this.changed(); });
    }
    $("new-mission").addEventListener("submit", (e) => { e.preventDefault(); this.submit(); });
  }

  /** @param {"start"|"target"} mode */
  setPick(mode) {
    this.pickMode = mode;
    $("pick-start").classList.toggle("active", mode === "start");
    $("pick-target").classList.toggle("active", mode === "target");
  }

  showWeights() {
    const mode = this.weightMode();
    $("w-slider").hidden = mode !== "slider";
    $("w-ahp").hidden = mode !== "ahp";
    const w = Number($("w-target").value);
    $("w-out").textContent = `W_o1 = ${w.toFixed(2)}, W_o2 = ${(1 - w).toFixed(2)}`;
  }

  weightMode() {
    const el = /** @type {HTMLInputElement|null} */ (document.querySelector('input[name="wmode"]:checked'));
    return el ? el.value : "slider";
  }

  /** A point picked on the map. @param {"start"|"target"} mode @param {Pose} p */
  picked(mode, p) {
    this.touched = true;
    if (mode === "start") {
      this.start = p;
      $("start-out").textContent = `(${p.x_m}, ${p.y_m}) m, heading ${p.heading_deg}°`;
      this.setPick("target");
    } else {
      this.target = { x_m: p.x_m, y_m: p.y_m };
      $("target-out").textContent = `(${p.x_m}, ${p.y_m}) m`;
      this.setPick("start");
    }
    this.changed();
  }

  /** @param {number} seed */
  async loadSeed(seed) {
    const reply = await this.link.request({ type: "map", seed });
    if (!reply.ok) { this.show(reply.problems, reply.error); return; }
    this.useMap(reply.result, `built-in map, seed ${seed}`);
  }

  async upload() {
    const file = $("upload").files?.[0];
    if (!file) return;
    $("map-kind").textContent = `reading ${file.name}…`;
    let reply;
    try {
      const resp = await fetch("/api/maps", { method: "POST", body: file,
        headers: { "Content-Type": "application/json" } });
      reply = await resp.json();
      if (!resp.ok) {
        $("map-kind").textContent = `${file.name} refused`;
        const where = reply.field ? `${reply.field}: ` : "";
        this.show([{ field: "map", message: `${file.name}: ${reply.code}: ${where}${reply.message}` }], reply);
        return;
      }
    } catch (err) {
      $("map-kind").textContent = `${file.name}: upload failed (${err})`;
      return;
    }
    this.useMap(reply, `${reply.kind}: ${file.name}`);
  }

  /** @param {Record<string, any>} doc @param {string} label */
  useMap(doc, label) {
    this.map = doc.map;
    this.base = doc.request;
    if (doc.start) this.start = { heading_deg: 0, ...doc.start };
    if (doc.target) this.target = doc.target;
    if (this.base) {
      const w = this.base.wind || {};
      $("wind-speed").value = String(w.speed_m_s ?? 0);
      $("wind-towards").value = String(w.towards_deg ?? 0);
      const mo = this.base.planner?.max_outage_s;
      $("max-outage").value = mo == null ? "" : String(mo);
      if (this.base.weights) $("w-target").value = String(this.base.weights.w_target);
    }
    $("start-out").textContent = this.start
      ? `(${this.start.x_m}, ${this.start.y_m}) m, heading ${this.start.heading_deg}°` : "not set";
    $("target-out").textContent = this.target ? `(${this.target.x_m}, ${this.target.y_m}) m` : "not set";
    $("map-kind").textContent = label;
    this.showWeights();
    this.changed();
  }

  /** The MissionRequest the form describes. @returns {Record<string, any>} */
  request() {
    const req = structuredClone(this.base || {});
    req.mission_id = $("mission-id").value.trim();
    req.vehicle_id = $("vehicle-id").value.trim();
    if (this.map) req.map = this.map;
    if (this.start) req.start = this.start; else delete req.start;
    if (this.target) req.target = this.target; else delete req.target;
    if (this.weightMode() === "slider") {
      const w = Number($("w-target").value);
      req.weights = { w_target: w, w_connectivity: 1 - w };
      delete req.ahp;
    } else {
      const ahp = /** @type {HTMLSelectElement} */ (document.getElementById("ahp"));
      req.ahp = { dh_over_bsh: Number(ahp.value) };
      delete req.weights;
    }
    req.wind = { ...(req.wind || {}), speed_m_s: num($("wind-speed").value),
      towards_deg: num($("wind-towards").value) };
    const mo = $("max-outage").value.trim();
    req.planner = { ...(req.planner || {}), max_outage_s: mo === "" ? null : num(mo) };
    return req;
  }

  changed() {
    this.onChange();
    clearTimeout(this.timer);
    this.timer = window.setTimeout(() => this.validate(), 120);
  }

  async validate() {
    const reply = await this.link.request({ type: "validate", request: this.request() });
    this.validations++;
    this.show(reply.ok ? [] : reply.problems, reply.ok ? null : reply.error);
    document.body.dataset.validations = String(this.validations);
    return reply;
  }

  /**
   * Show problems at their fields (longest matching field name), the rest at the end.
   * @param {FieldProblem[]} problems @param {Record<string, any>|null} error
   */
  show(problems, error) {
    const slots = [...document.querySelectorAll("#new-mission .field-error")];
    for (const s of slots) s.textContent = "";
    const list = $("problems");
    list.textContent = "";
    const all = problems.length ? problems : error ? [{ field: error.field ?? null, message: error.message }] : [];
    for (const p of all) {
      const field = p.field || "";
      let best = /** @type {Element|null} */ (null), len = -1;
      for (const s of slots) {
        const f = s.getAttribute("data-field") || "";
        if ((field === f || field.startsWith(f + ".") || f === "") && f.length > len) {
          best = s; len = f.length;
        }
      }
      const text = friendly(field, p.message);
      if (best) best.textContent = best.textContent ? `${best.textContent}; ${text}` : text;
      const li = document.createElement("li");
      li.textContent = field ? `${field}: ${text}` : text;
      li.dataset.field = field;
      list.append(li);
    }
  }

  async submit() {
    const out = $("submit-result");
    out.textContent = "sending…";
    const reply = await this.link.request({ type: "submit", request: this.request() });
    if (!reply.ok) {
      out.textContent = `refused: ${reply.error?.code}`;
      this.show(reply.problems, reply.error);
      return;
    }
    out.textContent = `${reply.result.mission_id} accepted by ${reply.result.planner_id}`;
    this.show([], null);
    freshIds();
    this.onAccepted(reply);
  }
}

/** @param {string} v */
function num(v) { return v.trim() === "" ? null : Number(v); }

/** @param {string} field @param {string} message */
function friendly(field, message) {
  if ((field === "start" || field === "target") && message === "Field required") {
    return "required: click on the map";
  }
  return message;
}
