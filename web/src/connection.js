// The session WebSocket: hello on every (re)connect, messages out to handlers, reconnect with backoff.
// A refused token or an ended session is final; anything else (the encoder restarting, Wi-Fi dropping)
// is retried after 0.25, 0.5, 1, ... 8 s, with jitter so many headsets do not come back in step.

import { CLOSE_BAD_TOKEN, CLOSE_SESSION_ENDED, ProtocolError, parseServer, parseVideo } from './protocol.js';

const MAX_BUFFERED = 64 * 1024; // bytes queued in the socket: past this a pose is skipped, not queued behind

export function backoffMs(attempt, random = Math.random) {
  return Math.min(8000, 250 * 2 ** attempt) * (0.5 + random() / 2);
}

export class Connection {
  /**
   * handlers: hello() -> the hello text for this connect; message(m) for JSON messages; video(packet);
   * state(name, detail) with name in connecting | open | reconnecting | ended | refused.
   */
  constructor(url, handlers) {
    this.url = url;
    this.on = handlers;
    this.attempt = 0;
    this.final = false;
    this.ws = null;
    this.timer = null;
  }

  open() {
    this.on.state('connecting', this.url);
    const ws = new WebSocket(this.url);
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    ws.onopen = () => {
      ws.send(this.on.hello());
      this.on.state('open');
    };
    ws.onmessage = (ev) => this.receive(ev.data);
    ws.onclose = (ev) => this.closed(ev.code, ev.reason);
  }

  receive(data) {
    try {
      if (typeof data === 'string') {
        const m = parseServer(data);
        if (m.type === 'config') this.attempt = 0; // the encoder took our hello: the link is good again
        if (m.type === 'error' && (m.code === 'bad-token' || m.code === 'hello-first')) this.final = 'refused';
        if (m.type === 'error' && m.code === 'session-ended') this.final = 'ended';
        this.on.message(m);
      } else {
        this.on.video(parseVideo(data));
      }
    } catch (e) {
      if (!(e instanceof ProtocolError)) throw e;
      console.warn('instantxr: ignored a malformed message from the encoder:', e.message);
    }
  }

  closed(code, reason) {
    this.ws = null;
    if (code === CLOSE_BAD_TOKEN) this.final = 'refused';
    if (code === CLOSE_SESSION_ENDED) this.final = 'ended';
    if (this.final) {
      this.on.state(this.final, reason);
      return;
    }
    const delay = backoffMs(this.attempt++);
    this.on.state('reconnecting', delay);
    this.timer = setTimeout(() => this.open(), delay);
  }

  /** Send if the socket is open and not congested; returns whether it went. */
  send(text) {
    const ws = this.ws;
    if (!ws || ws.readyState !== WebSocket.OPEN || ws.bufferedAmount > MAX_BUFFERED) return false;
    ws.send(text);
    return true;
  }
}
