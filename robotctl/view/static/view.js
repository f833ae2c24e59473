// robotctl view: polls the view server (same origin) and draws what the daemon publishes.
// No external assets, no inline script (the server's Content-Security-Policy forbids both).
// window.robotctlView exposes what was drawn, for tests: lastDrawn {seq, frameSeq, live,
// centroids, marks, canvas}, framesDrawn, fps, lastAnswer (the daemon's answer to the last
// button). A snapshot's frame (frame_seq) is newer than its decision (seq) while the robot
// moves: "live" frames are taken during the action, the others are a step's sensing.
"use strict";

(() => {
  const POLL_MS = 90;       // snapshots: about 10 a second (the daemon encodes at most 12.5)
  const EPISODES_MS = 2000; // the learning curve
  const MARK = "#00e5ff";   // centroid markers (a colour no classifier class uses by default)

  const $ = (id) => document.getElementById(id);
  const view = {
    lastDrawn: null, framesDrawn: 0, fps: 0, lastAnswer: null, snapshot: null,
    episodes: [], evaluation: [], link: "connecting",
  };
  window.robotctlView = view;
  const frameTimes = [];
  let drawing = false;

  // ---- helpers ---------------------------------------------------------------------------
  const fmt = (x, digits = 3) => (x === null || x === undefined ? "-" : Number(x).toFixed(digits));
  const vec = (v, digits = 2) => (v ? "(" + v.map((x) => fmt(x, digits)).join(", ") + ")" : "-");

  // write the DOM only when something changed: every write costs the browser a layout
  function setText(el, text) {
    if (el.textContent !== text) el.textContent = text;
  }
  function setClass(el, name) {
    if (el.className !== name) el.className = name;
  }
  function setBadge(el, text, kind) {
    setText(el, text);
    setClass(el, "badge" + (kind ? " " + kind : ""));
  }

  // viridis, 9 anchors interpolated
  const VIRIDIS = [[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
    [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]];
  function viridisRGB(t) {
    t = Math.min(1, Math.max(0, t)) * (VIRIDIS.length - 1);
    const i = Math.min(VIRIDIS.length - 2, Math.floor(t));
    const f = t - i;
    return VIRIDIS[i].map((a, k) => Math.round(a + f * (VIRIDIS[i + 1][k] - a)));
  }
  let heat = null;  // the value grid's own small canvas

  // ---- the camera --------------------------------------------------------------------------
  function drawCamera(v, img) {
    const canvas = $("camera");
    const ctx = canvas.getContext("2d");
    const [sw, sh] = v.frame.source_size;
    const sx = canvas.width / sw;
    const sy = canvas.height / sh;
    ctx.imageSmoothingEnabled = false;
    ctx.textAlign = "left";
    ctx.drawImage(img, 0, 0, canvas.width, canvas.height);
    // the image centre (what the centre task steers the patch to)
    const cx = canvas.width / 2;
    const cy = canvas.height / 2;
    ctx.strokeStyle = "rgba(255,255,255,0.9)";
    ctx.lineWidth = 1;
    ctx.setLineDash([4, 4]);
    ctx.beginPath();
    ctx.moveTo(cx - 22, cy); ctx.lineTo(cx + 22, cy);
    ctx.moveTo(cx, cy - 22); ctx.lineTo(cx, cy + 22);
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.strokeRect(cx - 3, cy - 3, 6, 6);
    // each centroid: centroids are in full-resolution pixels, pixel i centred at i
    const marks = {};
    for (const [name, p] of Object.entries(v.centroids || {})) {
      if (!p) continue;
      const x = (p[0] + 0.5) * sx;
      const y = (p[1] + 0.5) * sy;
      marks[name] = [x, y];
      ctx.lineWidth = 5;
      ctx.strokeStyle = "rgba(0,0,0,0.65)";
      cross(ctx, x, y);
      ctx.lineWidth = 2;
      ctx.strokeStyle = MARK;
      cross(ctx, x, y);
      ctx.beginPath();
      ctx.arc(x, y, 16, 0, 2 * Math.PI);
      ctx.stroke();
      const label = `${name} (${p[0].toFixed(1)}, ${p[1].toFixed(1)})`;
      ctx.font = "bold 13px sans-serif";
      const tw = ctx.measureText(label).width;
      const lx = Math.min(x + 22, canvas.width - tw - 6);
      const ly = Math.max(y - 22, 18);
      ctx.fillStyle = "rgba(0,0,0,0.6)";
      ctx.fillRect(lx - 4, ly - 14, tw + 8, 19);
      ctx.fillStyle = MARK;
      ctx.fillText(label, lx, ly);
    }
    ctx.font = "12px sans-serif";
    ctx.fillStyle = "rgba(255,255,255,0.85)";
    const kind = v.live ? "live" : "sensed";
    ctx.fillText(`frame ${v.frame_seq} (${kind})  episode ${v.episode + 1} step ${v.step + 1}`,
      8, canvas.height - 8);
    view.lastDrawn = {
      seq: v.seq, frameSeq: v.frame_seq, live: v.live, centroids: v.centroids, marks,
      canvas: [canvas.width, canvas.height],
      source: [sw, sh], at: performance.now(),
    };
    canvas.dataset.frameSeq = String(v.frame_seq);
    view.framesDrawn += 1;
    const now = performance.now();
    frameTimes.push(now);
    while (frameTimes.length && frameTimes[0] < now - 2000) frameTimes.shift();
    view.fps = frameTimes.length > 1
      ? (frameTimes.length - 1) * 1000 / (frameTimes[frameTimes.length - 1] - frameTimes[0]) : 0;
  }

  function cross(ctx, x, y) {
    ctx.beginPath();
    ctx.moveTo(x - 11, y); ctx.lineTo(x + 11, y);
    ctx.moveTo(x, y - 11); ctx.lineTo(x, y + 11);
    ctx.stroke();
  }

  async function showFrame(v) {
    if (drawing || !v.frame || !v.frame.jpeg) return;
    if (view.lastDrawn && view.lastDrawn.frameSeq === v.frame_seq) return;
    drawing = true;
    try {
      const img = new Image();
      img.src = "data:image/jpeg;base64," + v.frame.jpeg;
      await img.decode();
      drawCamera(v, img);
    } catch (e) {
      // a frame that fails to decode is skipped; the next one replaces it
    } finally {
      drawing = false;
    }
  }

  // ---- the value surface -----------------------------------------------------------------
  function drawValue(v) {
    const canvas = $("value");
    const ctx = canvas.getContext("2d");
    const W = canvas.width;
    const H = canvas.height;
    ctx.clearRect(0, 0, W, H);
    const val = v.value;
    const left = 52; const top = 10; const size = Math.min(W - left - 78, H - top - 46);
    if (!val) {
      ctx.fillStyle = "#5f6b7a";
      ctx.fillText("no value surface (the task's actions are not 2-D)", left, top + 20);
      return;
    }
    const n = val.n;
    const q = val.q;
    const finite = q.filter((x) => x !== null);
    const lo = Math.min(...finite);
    const hi = Math.max(...finite);
    const span = hi - lo || 1;
    const toX = (a) => left + ((a - val.lo) / (val.hi - val.lo)) * size;
    const toY = (a) => top + size - ((a - val.lo) / (val.hi - val.lo)) * size;
    // the grid as an n x n image scaled up (one drawImage, not n * n rectangles)
    if (!heat || heat.width !== n) {
      heat = document.createElement("canvas");
      heat.width = n;
      heat.height = n;
    }
    const hctx = heat.getContext("2d");
    const pixels = hctx.createImageData(n, n);
    for (let i = 0; i < n; i++) {        // row i: right wheel, drawn bottom to top
      for (let j = 0; j < n; j++) {      // column j: left wheel
        const x = q[i * n + j];
        const c = x === null ? [153, 153, 153] : viridisRGB((x - lo) / span);
        const k = 4 * ((n - 1 - i) * n + j);
        pixels.data[k] = c[0]; pixels.data[k + 1] = c[1]; pixels.data[k + 2] = c[2];
        pixels.data[k + 3] = 255;
      }
    }
    hctx.putImageData(pixels, 0, 0);
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(heat, left, top, size, size);
    ctx.strokeStyle = "#1d232b";
    ctx.lineWidth = 1;
    ctx.strokeRect(left, top, size, size);
    // axes
    ctx.fillStyle = "#1d232b";
    ctx.font = "12px sans-serif";
    ctx.textAlign = "center";
    for (const t of [-1, -0.5, 0, 0.5, 1]) {
      ctx.fillText(String(t), toX(t), top + size + 15);
    }
    ctx.fillText("left wheel", left + size / 2, top + size + 32);
    ctx.textAlign = "right";
    for (const t of [-1, -0.5, 0, 0.5, 1]) ctx.fillText(String(t), left - 6, toY(t) + 4);
    ctx.save();
    ctx.translate(14, top + size / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "center";
    ctx.fillText("right wheel", 0, 0);
    ctx.restore();
    // colour bar: one gradient
    const bx = left + size + 16;
    const bar = ctx.createLinearGradient(0, top + size, 0, top);
    VIRIDIS.forEach((c, k) => bar.addColorStop(k / (VIRIDIS.length - 1), `rgb(${c[0]},${c[1]},${c[2]})`));
    ctx.fillStyle = bar;
    ctx.fillRect(bx, top, 14, size);
    ctx.strokeRect(bx, top, 14, size);
    ctx.textAlign = "left";
    ctx.fillStyle = "#1d232b";
    ctx.fillText(fmt(hi, 3), bx + 18, top + 10);
    ctx.fillText(fmt(lo, 3), bx + 18, top + size);
    ctx.fillText("Q", bx + 18, top + size / 2);
    // wires, the greedy action, the action taken
    for (const w of val.wires || []) {
      ctx.beginPath();
      ctx.arc(toX(w[0]), toY(w[1]), 6, 0, 2 * Math.PI);
      ctx.fillStyle = "#fff";
      ctx.fill();
      ctx.lineWidth = 2;
      ctx.strokeStyle = "#000";
      ctx.stroke();
    }
    if (val.greedy) diamond(ctx, toX(val.greedy[0]), toY(val.greedy[1]), 9, "#ff1744");
    if (v.action && v.action.length === 2) {
      const x = toX(v.action[0]);
      const y = toY(v.action[1]);
      ctx.lineWidth = 4;
      ctx.strokeStyle = "#fff";
      xMark(ctx, x, y);
      ctx.lineWidth = 2;
      ctx.strokeStyle = "#000";
      xMark(ctx, x, y);
    }
  }

  function diamond(ctx, x, y, r, fill) {
    ctx.beginPath();
    ctx.moveTo(x, y - r); ctx.lineTo(x + r, y); ctx.lineTo(x, y + r); ctx.lineTo(x - r, y);
    ctx.closePath();
    ctx.fillStyle = fill;
    ctx.fill();
    ctx.lineWidth = 1.5;
    ctx.strokeStyle = "#fff";
    ctx.stroke();
  }

  function xMark(ctx, x, y) {
    ctx.beginPath();
    ctx.moveTo(x - 7, y - 7); ctx.lineTo(x + 7, y + 7);
    ctx.moveTo(x + 7, y - 7); ctx.lineTo(x - 7, y + 7);
    ctx.stroke();
  }

  // ---- the learning curve ------------------------------------------------------------------
  function drawCurve() {
    const canvas = $("curve");
    // drawn at the width it is shown (a phone's or a laptop's), not stretched from another
    const shownW = Math.round(canvas.clientWidth);
    const shownH = Math.round(canvas.clientHeight);
    if (shownW > 0 && canvas.width !== shownW) canvas.width = shownW;
    if (shownH > 0 && canvas.height !== shownH) canvas.height = shownH;
    const ctx = canvas.getContext("2d");
    const W = canvas.width;
    const H = canvas.height;
    ctx.clearRect(0, 0, W, H);
    const rows = view.episodes;
    const greedy = view.evaluation.map((e) => e.final_distance).filter((x) => x !== null);
    const left = 56; const right = 16; const top = 12; const bottom = 36;
    const pw = W - left - right; const ph = H - top - bottom;
    const ys = rows.map((e) => e.final_distance).filter((x) => x !== null);
    const ymax = Math.max(0.05, ...ys, ...greedy) * 1.05;
    // the greedy evaluation, when there is one, is drawn one column right of the last episode
    const n = Math.max(rows.length + (greedy.length ? 2 : 0), 2);
    const toX = (i) => left + (i / (n - 1)) * pw;
    const toY = (y) => top + ph - (y / ymax) * ph;
    ctx.strokeStyle = "#d9dee5";
    ctx.fillStyle = "#5f6b7a";
    ctx.font = "12px sans-serif";
    ctx.lineWidth = 1;
    ctx.textAlign = "right";
    for (let k = 0; k <= 4; k++) {
      const y = (ymax * k) / 4;
      ctx.beginPath(); ctx.moveTo(left, toY(y)); ctx.lineTo(left + pw, toY(y)); ctx.stroke();
      ctx.fillText(y.toFixed(2), left - 6, toY(y) + 4);
    }
    ctx.textAlign = "center";
    const step = Math.max(1, Math.ceil(n / 12));
    for (let i = 0; i < rows.length; i += step) ctx.fillText(String(rows[i].index + 1), toX(i), top + ph + 16);
    ctx.fillText("episode", left + pw / 2, top + ph + 32);
    if (!rows.length) {
      ctx.fillText("no finished episode yet", left + pw / 2, top + ph / 2);
      return;
    }
    // final distance per episode
    ctx.strokeStyle = "rgba(30,136,229,0.55)";
    ctx.lineWidth = 1.2;
    ctx.beginPath();
    let pen = false;
    rows.forEach((e, i) => {
      if (e.final_distance === null) { pen = false; return; }
      if (pen) ctx.lineTo(toX(i), toY(e.final_distance)); else ctx.moveTo(toX(i), toY(e.final_distance));
      pen = true;
    });
    ctx.stroke();
    rows.forEach((e, i) => {
      if (e.final_distance === null) return;
      if (e.explore_p === 0) {
        diamond(ctx, toX(i), toY(e.final_distance), 5, "#ff1744");
      } else {
        ctx.beginPath();
        ctx.arc(toX(i), toY(e.final_distance), 2.5, 0, 2 * Math.PI);
        ctx.fillStyle = "#1e88e5";
        ctx.fill();
      }
    });
    // mean of the last 5
    ctx.strokeStyle = "#0d47a1";
    ctx.lineWidth = 2.5;
    ctx.beginPath();
    pen = false;
    rows.forEach((e, i) => {
      const window = rows.slice(Math.max(0, i - 4), i + 1).map((r) => r.final_distance).filter((x) => x !== null);
      if (!window.length) return;
      const m = window.reduce((a, b) => a + b, 0) / window.length;
      if (pen) ctx.lineTo(toX(i), toY(m)); else ctx.moveTo(toX(i), toY(m));
      pen = true;
    });
    ctx.stroke();
    greedy.forEach((y) => diamond(ctx, toX(rows.length + 1), toY(y), 5, "#ff1744"));
    if (greedy.length) {
      const m = greedy.reduce((a, b) => a + b, 0) / greedy.length;
      ctx.strokeStyle = "#ff1744";
      ctx.lineWidth = 2.5;
      ctx.beginPath(); ctx.moveTo(toX(rows.length + 0.6), toY(m)); ctx.lineTo(toX(rows.length + 1.4), toY(m)); ctx.stroke();
      ctx.fillStyle = "#5f6b7a";
      ctx.textAlign = "center";
      ctx.fillText("greedy", toX(rows.length + 1), top + ph + 16);
    }
  }

  // ---- numbers, badges, the reset prompt ---------------------------------------------------
  function render(data) {
    view.snapshot = data;
    view.link = data.link;
    if (data.link !== "connected") {
      setBadge($("daemon-link"), "daemon unreachable", "bad");
      if ($("daemon-link").title !== (data.error || "")) $("daemon-link").title = data.error || "";
      return;
    }
    const d = data.daemon;
    setBadge($("daemon-link"), "daemon: connected", "ok");
    if ($("daemon-link").title) $("daemon-link").title = "";
    const robot = d.link || "?";
    setBadge($("robot-link"), "robot link: " + (d.state === "reconnecting" ? "reconnecting" : robot),
      robot === "connected" ? "ok" : "warn");
    setBadge($("run-state"), "state: " + (d.state || "?"),
      d.state === "running" ? "ok" : d.state === "paused" || d.waiting_reset ? "warn" : "");
    setText($("n-episode"), d.episode !== undefined ? String(d.episode + 1) : "-");
    setText($("n-step"), d.step !== undefined ? String(d.step + 1) : "-");
    setText($("n-drop"), d.drop_rate !== undefined ? (100 * d.drop_rate).toFixed(1) + " %" : "-");
    setText($("n-p99"), d.loop_p99_ms !== null && d.loop_p99_ms !== undefined ? fmt(d.loop_p99_ms, 2) + " ms" : "-");
    setText($("n-fps"), view.fps.toFixed(1) + " / s");
    const banner = $("reset");
    if (d.waiting_reset) {
      setText($("reset-prompt"), d.waiting_reset);
      if (banner.hidden) banner.hidden = false;
    } else if (!banner.hidden) {
      banner.hidden = true;
    }
    if ($("btn-reset").disabled !== !d.waiting_reset) $("btn-reset").disabled = !d.waiting_reset;
    const v = d.view;
    if (!v) return;
    setText($("n-state"), vec(v.state, 3));
    setText($("n-action"), vec(v.action, 2));
    const ex = $("n-explore");
    setText(ex, v.random ? "random" : "greedy");
    setText($("n-p"), fmt(v.explore_p, 2));
    setClass(ex, v.random ? "random" : "greedy");
    setText($("n-distance"), fmt(v.distance, 3));
    if (view.valueSeq !== v.seq) {
      view.valueSeq = v.seq;
      drawValue(v);
    }
    showFrame(v);
  }

  async function poll() {
    const t0 = performance.now();
    let data;
    try {
      const r = await fetch("api/snapshot", { cache: "no-store" });
      data = r.ok ? await r.json() : { link: "unreachable", error: `view server: HTTP ${r.status}` };
    } catch (e) {
      data = { link: "unreachable", error: "view server unreachable" };
    }
    render(data);
    setTimeout(poll, Math.max(0, POLL_MS - (performance.now() - t0)));
  }

  async function pollEpisodes() {
    try {
      const r = await fetch("api/episodes?since=" + view.episodes.length, { cache: "no-store" });
      const a = await r.json();
      if (a.ok) {
        if (a.total < view.episodes.length) view.episodes = [];  // another run
        const evaluation = a.evaluation || [];
        if (a.episodes.length || !view.episodes.length || evaluation.length !== view.evaluation.length) {
          view.episodes = view.episodes.concat(a.episodes);
          view.evaluation = evaluation;
          drawCurve();
        }
      }
    } catch (e) {
      // shown by the snapshot's link badge
    }
    setTimeout(pollEpisodes, EPISODES_MS);
  }

  // ---- buttons: each asks the daemon through the view server; the answer is shown -------
  async function act(command) {
    const out = $("answer");
    out.textContent = command + ": asking the daemon ...";
    let a;
    try {
      const r = await fetch("api/control/" + command, {
        method: "POST", headers: { "X-Robotctl-View": "1" }, cache: "no-store",
      });
      a = await r.json();
    } catch (e) {
      a = { ok: false, command, error: "view server unreachable" };
    }
    view.lastAnswer = a;
    out.dataset.command = command;
    out.dataset.ok = String(Boolean(a.ok));
    out.className = a.ok ? "" : "refused";
    const parts = [`${command}: ${a.ok ? "done" : "refused: " + a.error}`];
    if (a.ok) {
      parts.push(`state ${a.state}`, `paused ${a.paused}`);
      if (a.stopping) parts.push("stopping");
      if (a.waiting_reset) parts.push(`waiting: ${a.waiting_reset}`);
    }
    out.textContent = parts.join(", ");
  }

  let stopArmed = null;
  function stop() {
    const b = $("btn-stop");
    if (stopArmed === null) {  // a second click within 3 s stops, as robotctl ctl stop does
      b.textContent = "Click again to stop";
      b.classList.add("armed");
      stopArmed = setTimeout(() => {
        stopArmed = null;
        b.textContent = "Stop";
        b.classList.remove("armed");
      }, 3000);
      return;
    }
    clearTimeout(stopArmed);
    stopArmed = null;
    b.textContent = "Stop";
    b.classList.remove("armed");
    act("stop");
  }

  $("btn-pause").addEventListener("click", () => act("pause"));
  $("btn-resume").addEventListener("click", () => act("resume"));
  $("btn-reset").addEventListener("click", () => act("reset-done"));
  $("btn-stop").addEventListener("click", stop);
  (() => {
    const c = $("camera");
    const ctx = c.getContext("2d");
    ctx.save();
    ctx.fillStyle = "#aeb8c4";
    ctx.font = "16px sans-serif";
    ctx.textAlign = "center";
    ctx.fillText("no frame yet: the camera shows once the robot has taken a step", c.width / 2,
      c.height / 2);
    ctx.restore();
  })();
  window.addEventListener("resize", drawCurve);
  drawCurve();
  poll();
  pollEpisodes();
})();
