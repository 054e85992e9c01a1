// @ts-check
/**
 * The page's WebSocket to the console: events in, commands out (each answered by a reply with
 * the same `ref`), reconnecting every second while the console is away.
 * @module link
 */

/**
 * @typedef {{code: string, message: string, field?: string|null, mission_id?: string|null}} ErrorReply
 * @typedef {{field: string|null, message: string}} FieldProblem
 * @typedef {{type: "reply", ref: number, command: string|null, ok: boolean, result: any,
 *   error: ErrorReply|null, problems: FieldProblem[]}} Reply
 * @typedef {{type: string, [key: string]: any}} ConsoleEvent
 */

export class Link {
  /**
   * @param {string} url
   * @param {(ev: ConsoleEvent) => void} onEvent every event but replies
   * @param {(state: "open"|"closed"|"connecting") => void} onState
   */
  constructor(url, onEvent, onState) {
    this.url = url;
    this.onEvent = onEvent;
    this.onState = onState;
    /** @type {WebSocket|null} */
    this.ws = null;
    this.nextRef = 1;
    /** @type {Map<number, (r: Reply) => void>} */
    this.waiting = new Map();
    this.connect();
  }

  connect() {
    this.onState("connecting");
    const ws = new WebSocket(this.url);
    this.ws = ws;
    ws.onopen = () => this.onState("open");
    ws.onmessage = (m) => {
      const data = JSON.parse(m.data);
      for (const ev of Array.isArray(data) ? data : [data]) this.dispatch(ev);
    };
    ws.onclose = () => {
      this.onState("closed");
      for (const [ref, resolve] of this.waiting) {
        resolve({ type: "reply", ref, command: null, ok: false, result: null, problems: [],
          error: { code: "internal", message: "the console connection closed" } });
      }
      this.waiting.clear();
      setTimeout(() => this.connect(), 1000);
    };
  }

  /** @param {ConsoleEvent} ev */
  dispatch(ev) {
    if (ev.type === "reply") {
      const resolve = this.waiting.get(ev.ref);
      if (resolve) {
        this.waiting.delete(ev.ref);
        resolve(/** @type {Reply} */ (ev));
      }
      return;
    }
    this.onEvent(ev);
  }

  /**
   * Send a command; resolves with its reply.
   * @param {Record<string, any>} command
   * @returns {Promise<Reply>}
   */
  request(command) {
    const ref = this.nextRef++;
    return new Promise((resolve) => {
      if (!this.ws || this.ws.readyState !== WebSocket.OPEN) {
        resolve({ type: "reply", ref, command: null, ok: false, result: null, problems: [],
          error: { code: "internal", message: "not connected to the console" } });
        return;
      }
      this.waiting.set(ref, resolve);
      this.ws.send(JSON.stringify({ ...command, ref }));
    });
  }
}
