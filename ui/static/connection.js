// The page's links to its server: JSON requests that turn an error reply into an Error with
// the server's message, and WebSockets that reconnect by themselves with a growing back-off.

export const BACKOFF_FIRST_MS = 500;
export const BACKOFF_MAX_MS = 8000;

/** An error the server answered (`{"error": "..."}` with a 4xx/5xx status), or no answer. */
export class RequestError extends Error {
  constructor(message, status) {
    super(message);
    this.status = status;
  }
}

/** fetch() a JSON reply ({} for an empty one); `body` is sent as JSON unless it is a Blob. */
export async function request(method, path, body) {
  const init = {method, headers: {}};
  if (body instanceof Blob) {
    init.body = body;
    init.headers["Content-Type"] = body.type || "application/octet-stream";
  } else if (body !== undefined) {
    init.body = JSON.stringify(body);
    init.headers["Content-Type"] = "application/json";
  }
  let response;
  try {
    response = await fetch(path, init);
  } catch (error) {
    throw new RequestError(`the page's server does not answer (${method} ${path})`, 0);
  }
  let data = null;
  try {
    data = await response.json();
  } catch (error) {
    data = null;
  }
  if (!response.ok) {
    const message = data && typeof data.error === "string" ? data.error : `${response.status} ${response.statusText}`;
    throw new RequestError(message, response.status);
  }
  return data ?? {};
}

/**
 * A WebSocket on `path` that reconnects after it closes: first after BACKOFF_FIRST_MS, doubling
 * up to BACKOFF_MAX_MS, back to the first once a message has come. `onMessage(event)`,
 * `onOpen()`, `onDown(retryMs)` (the link is lost; the next try is in retryMs).
 */
export class Link {
  constructor(path, {binary = false, onMessage, onOpen = () => {}, onDown = () => {}}) {
    Object.assign(this, {path, binary, onMessage, onOpen, onDown});
    this.backoffMs = BACKOFF_FIRST_MS;
    this.socket = null;
    this.closed = false;
    this.connect();
  }

  connect() {
    const url = new URL(this.path, location.href);
    url.protocol = location.protocol === "https:" ? "wss:" : "ws:";
    const socket = new WebSocket(url);
    if (this.binary) socket.binaryType = "blob";
    this.socket = socket;
    socket.onopen = () => this.onOpen();
    socket.onmessage = (event) => {
      this.backoffMs = BACKOFF_FIRST_MS;  // it holds: the next loss starts the back-off again
      this.onMessage(event);
    };
    socket.onclose = () => {
      if (this.closed || this.socket !== socket) return;
      const wait = this.backoffMs;
      this.backoffMs = Math.min(this.backoffMs * 2, BACKOFF_MAX_MS);
      this.onDown(wait);
      this.timer = setTimeout(() => this.connect(), wait);
    };
  }

  get open() {
    return this.socket && this.socket.readyState === WebSocket.OPEN;
  }

  close() {
    this.closed = true;
    clearTimeout(this.timer);
    if (this.socket) this.socket.close();
  }
}
