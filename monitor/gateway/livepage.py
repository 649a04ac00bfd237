"""A read-only live page on the gateway: every bearing's state and verdict, its latest envelope spectrum with
the fault frequencies marked, the recent alerts, and the daemon's status. It refreshes itself.

Served by the standard library's threading HTTP server, bound to localhost unless configured otherwise.
Read-only by construction: only GET and HEAD are answered (anything else is 405), and the only data route
returns a snapshot from a callable the daemon provides; nothing reaches back into the daemon.

Snapshot (``GET /api/snapshot``), produced by the daemon::

    {"gateway": str, "site": str, "uptime_s": float, "status": {str: number|str},
     "bearings": [{"id": str, "state": "ok"|"warning"|"alarm", "fault": str, "confidence": float,
                   "severity": str|float, "time_ns": int, "shaft_hz": float,
                   "frequencies": {"bpfo": Hz, "bpfi": Hz, "two_bsf": Hz, "ftf": Hz},
                   "spectrum": {"freq_hz": [..], "amplitude": [..]}}],
     "alerts": [{"time_ns": int, "bearing": str, "fault": str, "state": str, "severity": str|float,
                 "confidence": float}]}
"""
from __future__ import annotations

import json
import logging
import math
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Callable

log = logging.getLogger("bearing_monitor.livepage")

MARKER_COLOURS = {"bpfo": "#d62728", "bpfi": "#1f77b4", "two_bsf": "#2ca02c", "ftf": "#9467bd"}


def _json_safe(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>bearing-monitor: live</title>
<style>
 body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;background:#f6f7f9;color:#1b1f24}
 header{background:#1b1f24;color:#fff;padding:.6rem 1rem;display:flex;gap:1rem;flex-wrap:wrap;align-items:baseline}
 header h1{font-size:1.1rem;margin:0} header span{opacity:.8;font-size:.9rem}
 main{padding:1rem;display:grid;gap:1rem;grid-template-columns:repeat(auto-fit,minmax(min(100%,30rem),1fr))}
 section{background:#fff;border-radius:.5rem;padding:.8rem;box-shadow:0 1px 3px rgba(0,0,0,.12)}
 h2{font-size:1rem;margin:.1rem 0 .5rem} .state{border-radius:1rem;padding:.1rem .6rem;color:#fff;font-weight:600}
 .ok{background:#2e7d32} .warning{background:#ef8f00} .alarm{background:#c62828} .unknown{background:#616161}
 canvas{width:100%;height:14rem;display:block} table{border-collapse:collapse;width:100%;font-size:.9rem}
 td,th{text-align:left;padding:.2rem .4rem;border-bottom:1px solid #eee} .legend span{margin-right:.8rem;font-size:.85rem}
 #err{color:#c62828}
</style></head>
<body>
<header><h1>bearing-monitor</h1><span id="who"></span><span id="uptime"></span><span id="err"></span></header>
<main>
 <section id="alerts-box"><h2>Recent alerts</h2><table><thead><tr><th>time</th><th>bearing</th><th>state</th>
  <th>fault</th><th>confidence</th></tr></thead><tbody id="alerts"></tbody></table></section>
 <section id="status-box"><h2>Daemon status</h2><table><tbody id="status"></tbody></table></section>
</main>
<script>
const COLOURS = __COLOURS__;
const NAMES = {bpfo:"BPFO", bpfi:"BPFI", two_bsf:"2×BSF", ftf:"FTF"};
function text(el, s){ el.textContent = s; return el; }
function cell(tr, s){ text(tr.insertCell(), s); }
function fmtTime(ns){ return ns ? new Date(ns/1e6).toLocaleTimeString() : "–"; }
function drawSpectrum(canvas, b){
  const dpr = window.devicePixelRatio || 1, w = canvas.clientWidth, h = canvas.clientHeight;
  canvas.width = w*dpr; canvas.height = h*dpr;
  const g = canvas.getContext("2d"); g.scale(dpr, dpr); g.clearRect(0,0,w,h);
  const f = (b.spectrum||{}).freq_hz || [], a = (b.spectrum||{}).amplitude || [];
  const pad = {l:44, r:8, t:8, b:22}, fmax = f.length ? f[f.length-1] : 1;
  let amax = 0; for (const v of a) if (v > amax) amax = v; amax = 1.1 * amax || 1;
  const X = x => pad.l + (w-pad.l-pad.r)*x/fmax, Y = y => h-pad.b - (h-pad.t-pad.b)*y/amax;
  g.strokeStyle="#999"; g.lineWidth=1; g.strokeRect(pad.l, pad.t, w-pad.l-pad.r, h-pad.t-pad.b);
  g.fillStyle="#555"; g.font="11px sans-serif";
  g.textAlign = "center";
  for (let i=0;i<=4;i++){ const fx=fmax*i/4; g.fillText(fx.toFixed(0) + (i == 4 ? " Hz" : ""), Math.min(X(fx), w-22), h-6); }
  g.textAlign = "left"; g.fillText(amax.toPrecision(2), 2, pad.t+10);
  const fr = b.frequencies || {};
  for (const [k, col] of Object.entries(COLOURS)){
    const f0 = fr[k]; if (!f0) continue;
    g.strokeStyle = col; g.setLineDash([4,3]);
    for (let m=1; m*f0 < fmax && m <= 5; m++){ g.beginPath(); g.moveTo(X(m*f0), pad.t); g.lineTo(X(m*f0), h-pad.b); g.stroke(); }
  }
  g.setLineDash([]); g.strokeStyle="#1b1f24"; g.beginPath();
  for (let i=0;i<f.length;i++){ const x=X(f[i]), y=Y(a[i]); i ? g.lineTo(x,y) : g.moveTo(x,y); }
  g.stroke();
  canvas.dataset.points = String(f.length);
  canvas.dataset.markers = JSON.stringify(Object.fromEntries(Object.entries(fr).filter(([k]) => k in COLOURS).map(([k,v]) => [k, X(v)])));
}
function render(s){
  text(document.getElementById("who"), `${s.site||""} / ${s.gateway||""}`);
  text(document.getElementById("uptime"), `up ${Math.round(s.uptime_s||0)} s`);
  const main = document.querySelector("main");
  for (const b of s.bearings || []){
    const id = "b-" + b.id.replace(/[^a-z0-9_-]/gi, "_");
    let sec = document.getElementById(id);
    if (!sec){
      sec = document.createElement("section"); sec.id = id; sec.className = "bearing";
      sec.innerHTML = '<h2><span class="name"></span> <span class="state"></span></h2><p class="verdict"></p>' +
        '<canvas class="spectrum" aria-label="squared envelope spectrum"></canvas><div class="legend"></div>';
      const lg = sec.querySelector(".legend");
      for (const [k,c] of Object.entries(COLOURS)){ const sp=document.createElement("span"); sp.style.color=c; sp.textContent="┆ "+NAMES[k]; lg.appendChild(sp); }
      main.insertBefore(sec, document.getElementById("alerts-box"));
    }
    text(sec.querySelector(".name"), b.id);
    const st = sec.querySelector(".state"); st.className = "state " + (b.state || "unknown"); text(st, b.state || "unknown");
    text(sec.querySelector(".verdict"), `${b.fault} · confidence ${(100*(b.confidence||0)).toFixed(0)} % · severity ${b.severity ?? "–"} · shaft ${(b.shaft_hz||0).toFixed(2)} Hz · ${fmtTime(b.time_ns)}`);
    drawSpectrum(sec.querySelector("canvas"), b);
  }
  const tb = document.getElementById("alerts"); tb.replaceChildren();
  for (const a of (s.alerts || []).slice(-20).reverse()){
    const tr = tb.insertRow(); cell(tr, fmtTime(a.time_ns)); cell(tr, a.bearing); cell(tr, a.state); cell(tr, a.fault);
    cell(tr, (100*(a.confidence||0)).toFixed(0) + " %");
  }
  const st = document.getElementById("status"); st.replaceChildren();
  for (const [k,v] of Object.entries(s.status || {})){ const tr = st.insertRow(); cell(tr, k); cell(tr, typeof v === "object" ? JSON.stringify(v) : String(v)); }
}
async function refresh(){
  // A timeout, so a daemon that vanished mid-connection shows as gone instead of a request hanging forever.
  try { const r = await fetch("api/snapshot", {cache:"no-store", signal: AbortSignal.timeout(__TIMEOUT_MS__)});
        if (!r.ok) throw new Error(r.status);
        render(await r.json()); text(document.getElementById("err"), ""); document.body.dataset.loaded = "1"; }
  catch (e) { text(document.getElementById("err"), "daemon not answering"); }
}
refresh(); setInterval(refresh, __REFRESH_MS__);
</script></body></html>
"""


class LivePage:
    """Serve the live page from a snapshot callable, in a background thread.

    Parameters
    ----------
    snapshot : callable
        Returns the snapshot dict described in the module docstring; called once per request.
    host, port : str, int
        Bind address; localhost by default. ``port=0`` picks a free port (see `port` after `start`).
    refresh_s : float
        How often the page polls for a new snapshot.
    """

    def __init__(self, snapshot: Callable[[], dict], host: str = "127.0.0.1", port: int = 8080, refresh_s: float = 2.0) -> None:
        self.snapshot = snapshot
        self.host = host
        self._port = port
        self.page = (PAGE.replace("__COLOURS__", json.dumps(MARKER_COLOURS))
                     .replace("__REFRESH_MS__", str(int(refresh_s * 1000)))
                     .replace("__TIMEOUT_MS__", str(int(max(1.0, 2 * refresh_s) * 1000))).encode())
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return self._server.server_address[1] if self._server else self._port

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def start(self) -> "LivePage":
        page = self

        class Handler(BaseHTTPRequestHandler):
            server_version = "bearing-monitor"

            def log_message(self, fmt, *args):  # requests are not worth a log line each
                log.debug("live page: " + fmt, *args)

            def _send(self, status: int, body: bytes, ctype: str) -> None:
                self.send_response(status)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.send_header("X-Content-Type-Options", "nosniff")
                self.send_header("Content-Security-Policy",
                                 "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; connect-src 'self'; img-src data:")
                self.end_headers()
                if self.command != "HEAD":
                    self.wfile.write(body)

            def do_GET(self):
                path = self.path.split("?", 1)[0]
                if path in ("/", "/index.html"):
                    self._send(HTTPStatus.OK, page.page, "text/html; charset=utf-8")
                elif path == "/api/snapshot":
                    try:
                        body = json.dumps(_json_safe(page.snapshot())).encode()
                    except Exception:  # a broken snapshot must not take the server down
                        log.exception("live page snapshot failed")
                        self._send(HTTPStatus.INTERNAL_SERVER_ERROR, b'{"error":"snapshot failed"}', "application/json")
                        return
                    self._send(HTTPStatus.OK, body, "application/json")
                else:
                    self._send(HTTPStatus.NOT_FOUND, b"not found", "text/plain")

            do_HEAD = do_GET

            def _refuse(self):
                self._send(HTTPStatus.METHOD_NOT_ALLOWED, b"read-only", "text/plain")

            do_POST = do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _refuse

        self._server = ThreadingHTTPServer((self.host, self._port), Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, name="live-page", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None

    def __enter__(self) -> "LivePage":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
