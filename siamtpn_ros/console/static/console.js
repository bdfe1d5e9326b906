// The operator console's page: the live view with the tracker's box, a dragged box sets the target,
// a click turns the head to that point, held keys and buttons pan, tilt and zoom.
'use strict';
(() => {
  const view = document.getElementById('view');
  const stage = document.getElementById('stage');
  const ctx = view.getContext('2d');
  const text = (id, value) => { document.getElementById(id).textContent = value; };
  const COLOURS = { TRACKING: '#2ee66b', UNCERTAIN: '#ffd400', LOST: '#ff5252' };
  const MIN_SIDE = 4;  // frame pixels: a smaller box is not sent
  const CLICK_PX = 5;  // screen pixels: a press that moves less is a click (click-to-centre)
  const REPEAT_MS = 100;   // a held push is sent again this often: the controller drops it after 0.3 s
  // What each key pushes, REP 103 (pan + turns left, tilt + turns down, zoom + zooms in).
  const PUSHES = { ArrowLeft: ['pan', 1], ArrowRight: ['pan', -1], ArrowUp: ['tilt', -1],
                   ArrowDown: ['tilt', 1], '+': ['zoom', 1], '-': ['zoom', -1] };
  const BUTTONS = { 'pan-left': 'ArrowLeft', 'pan-right': 'ArrowRight', 'tilt-up': 'ArrowUp',
                    'tilt-down': 'ArrowDown', 'zoom-in': '+', 'zoom-out': '-' };
  // The token from the page's address goes with every request (the console's cookie carries it too).
  const token = new URLSearchParams(location.search).get('token');
  const auth = token ? { Authorization: `Bearer ${token}` } : {};

  let shown = null;    // {bitmap, meta}: the frame on the canvas
  let meta = null;     // the description of the JPEG that comes next
  let drag = null;     // {x0, y0, x1, y1, frame, cx, cy}: while the operator draws, the view stays on that frame
  const held = new Map();   // what is held now (a key's code, a button's id) -> its push [axis, sign]
  let repeat = null;    // the timer sending the held push again
  let sending = false;  // one head request at a time, in order: a release never overtakes a push or a click
  const outbox = [];    // [path, body] to send; a push waiting there is replaced by a newer push
  let frames = 0;

  function fit() {
    const scale = Math.min(stage.clientWidth / view.width, stage.clientHeight / view.height);
    view.style.width = `${view.width * scale}px`;
    view.style.height = `${view.height * scale}px`;
  }

  function framePoint(event) {
    const r = view.getBoundingClientRect();
    const x = (event.clientX - r.left) * view.width / r.width;
    const y = (event.clientY - r.top) * view.height / r.height;
    return [Math.min(Math.max(x, 0), view.width), Math.min(Math.max(y, 0), view.height)];
  }

  function dragBox() {
    return [Math.min(drag.x0, drag.x1), Math.min(drag.y0, drag.y1),
            Math.abs(drag.x1 - drag.x0), Math.abs(drag.y1 - drag.y0)];
  }

  function label(words, x, y, colour) {
    ctx.font = `${Math.max(12, view.width / 50)}px system-ui, sans-serif`;
    const width = ctx.measureText(words).width;
    const height = Math.max(12, view.width / 50) * 1.3;
    ctx.fillStyle = 'rgba(0, 0, 0, 0.6)';
    ctx.fillRect(x, y - height, width + 8, height);
    ctx.fillStyle = colour;
    ctx.fillText(words, x + 4, y - height * 0.25);
  }

  function box(b, colour, dashed) {
    ctx.lineWidth = Math.max(2, view.width / 320);
    ctx.strokeStyle = colour;
    ctx.setLineDash(dashed ? [8, 6] : []);
    ctx.strokeRect(b[0], b[1], b[2], b[3]);
    ctx.setLineDash([]);
  }

  function draw() {
    if (!shown) return;
    ctx.drawImage(shown.bitmap, 0, 0, view.width, view.height);
    const result = shown.meta.result;
    if (result) {
      const colour = COLOURS[result.state] || '#ddd';
      if (result.box) {
        box(result.box, colour, false);
        label(`${result.state} ${result.score.toFixed(2)}`, result.box[0], Math.max(result.box[1], 20), colour);
      }
      label(`${result.state}  score ${result.score.toFixed(2)}`, 0, view.height, colour);
    }
    if (drag) box(dragBox(), '#4fc3f7', true);
  }

  function showPose(pose) {
    text('pose', pose ? `pan ${pose.pan_deg.toFixed(1)}° tilt ${pose.tilt_deg.toFixed(1)}° `
                        + `zoom ${pose.zoom.toFixed(2)}×` : '–');
    window.consolePose = pose;   // for whoever checks the page
  }

  function showStatus(status) {
    showPose(status.pose);
    const state = document.getElementById('state');
    state.textContent = status.tracker_seen ? status.state : 'NO TRACKER';
    state.className = `state ${status.state}`;
    text('fps', status.tracker_seen ? status.fps.toFixed(1) : '–');
    text('latency', status.latency_ms == null ? '–' : status.latency_ms.toFixed(0));
  }

  function show(bitmap, description) {
    if (shown) shown.bitmap.close();
    shown = { bitmap, meta: description };
    window.consoleShown = description;   // what the canvas shows, for whoever checks the page
    if (view.width !== description.width || view.height !== description.height) {
      view.width = description.width;
      view.height = description.height;
      fit();
    }
    const result = description.result;
    text('score', result ? result.score.toFixed(2) : '–');
    view.dataset.stampSec = description.stamp.sec;
    view.dataset.stampNanosec = description.stamp.nanosec;
    view.dataset.frames = ++frames;
    draw();
  }

  function say(words, refused) {
    const message = document.getElementById('message');
    message.textContent = words;
    message.className = refused ? 'refused' : '';
  }

  async function post(path, body, keepalive = false) {
    try {
      const headers = { 'Content-Type': 'application/json', ...auth };
      const response = await fetch(path, { method: 'POST', headers, body: JSON.stringify(body), keepalive });
      const answer = await response.json().catch(() => ({}));
      return { ok: response.ok, words: answer.message || answer.error || response.statusText };
    } catch (error) {
      return { ok: false, words: `console unreachable: ${error}` };
    }
  }

  async function setTarget(b, stamp) {
    say('setting the target…', false);
    view.dataset.sentBox = b.join(',');   // what went to the tracker, for whoever checks the page
    view.dataset.sentStamp = `${stamp.sec}.${stamp.nanosec}`;
    const answer = await post('api/target', { x: b[0], y: b[1], w: b[2], h: b[3], stamp });
    say(answer.ok ? answer.words : `target refused: ${answer.words}`, !answer.ok);
  }

  async function stopTracking() {
    const answer = await post('api/stop', {});
    say(answer.ok ? answer.words : `stop failed: ${answer.words}`, !answer.ok);
  }

  // --- manual pan, tilt and zoom: sent while held, released on let-go, hidden page or lost focus ----------
  function currentPush() {
    const push = { pan: 0, tilt: 0, zoom: 0 };
    for (const [axis, sign] of held.values()) push[axis] = Math.max(-1, Math.min(1, push[axis] + sign));
    return push;
  }

  async function send(path, body) {
    const last = outbox[outbox.length - 1];
    if (path === 'api/manual' && last && last[0] === path) last[1] = body;
    else outbox.push([path, body]);
    if (sending) return;
    sending = true;
    while (outbox.length) {
      const [to, what] = outbox.shift();
      const answer = await post(to, what);
      if (to === 'api/centre') say(answer.ok ? answer.words : `click-to-centre refused: ${answer.words}`, !answer.ok);
      else if (!answer.ok) say(`manual control refused: ${answer.words}`, true);
    }
    sending = false;
  }

  function sendPush() {
    send('api/manual', currentPush());
  }

  function hold(what, push) {
    if (held.has(what)) return;
    held.set(what, push);
    sendPush();
    if (!repeat) repeat = setInterval(sendPush, REPEAT_MS);
  }

  function release(what) {
    if (!held.delete(what)) return;
    if (!held.size) {
      clearInterval(repeat);
      repeat = null;
      view.dataset.releasedAt = Date.now();   // when the operator let go, for whoever checks the page
    }
    sendPush();
  }

  function releaseAll(leaving) {
    if (!held.size && !leaving) return;
    held.clear();
    clearInterval(repeat);
    repeat = null;
    document.querySelectorAll('.ptz button').forEach((b) => b.classList.remove('held'));
    if (leaving) post('api/manual', { pan: 0, tilt: 0, zoom: 0 }, true);   // may outlive the page
    else sendPush();
  }

  function centreOn(x, y, stamp) {
    view.dataset.centred = `${x.toFixed(1)},${y.toFixed(1)}`;   // for whoever checks the page
    send('api/centre', { x, y, stamp });
  }

  function connect() {
    const url = new URL('ws', location.href);
    url.protocol = location.protocol === 'https:' ? 'wss:' : 'ws:';
    url.search = token ? `?token=${encodeURIComponent(token)}` : '';
    const ws = new WebSocket(url);
    ws.binaryType = 'blob';
    ws.onmessage = (event) => {
      if (typeof event.data === 'string') {
        const message = JSON.parse(event.data);
        showStatus(message.status);
        if (message.type === 'frame') meta = message;
        return;
      }
      const description = meta;
      meta = null;
      if (!description) return;
      createImageBitmap(event.data).then((bitmap) => {
        if (drag) bitmap.close();   // frozen on the frame being drawn on
        else show(bitmap, description);
      }).catch(() => {});
    };
    ws.onopen = () => say('', false);
    ws.onclose = () => {
      releaseAll(false);   // the console has released the head: a held key must be pressed again
      document.getElementById('state').textContent = 'DISCONNECTED';
      say('connection to the console lost: retrying', true);
      setTimeout(connect, 1000);
    };
  }

  view.addEventListener('pointerdown', (event) => {
    if (event.button !== 0 || !shown) return;
    const [x, y] = framePoint(event);
    drag = { x0: x, y0: y, x1: x, y1: y, frame: shown.meta, cx: event.clientX, cy: event.clientY };
    view.setPointerCapture(event.pointerId);
    event.preventDefault();
  });
  view.addEventListener('pointermove', (event) => {
    if (!drag) return;
    [drag.x1, drag.y1] = framePoint(event);
    draw();
  });
  view.addEventListener('pointerup', (event) => {
    if (!drag) return;
    [drag.x1, drag.y1] = framePoint(event);
    const b = dragBox();
    const stamp = drag.frame.stamp;
    const click = Math.hypot(event.clientX - drag.cx, event.clientY - drag.cy) < CLICK_PX;
    const [x, y] = [drag.x0, drag.y0];
    drag = null;
    draw();
    if (click) centreOn(x, y, stamp);
    else if (b[2] >= MIN_SIDE && b[3] >= MIN_SIDE) setTarget(b, stamp);
  });
  view.addEventListener('pointercancel', () => { drag = null; draw(); });
  document.getElementById('stop').addEventListener('click', stopTracking);
  document.addEventListener('keydown', (event) => {
    if (PUSHES[event.key]) {
      event.preventDefault();
      // By code: Shift+= gives '+' on the way down and may give '=' on the way up.
      if (!event.repeat) hold(event.code || event.key, PUSHES[event.key]);
      return;
    }
    if (event.key !== 'Escape') return;
    drag = null;
    draw();
    stopTracking();
  });
  document.addEventListener('keyup', (event) => release(event.code || event.key));
  for (const [id, key] of Object.entries(BUTTONS)) {
    const button = document.getElementById(id);
    button.addEventListener('pointerdown', (event) => {
      button.setPointerCapture(event.pointerId);
      button.classList.add('held');
      hold(id, PUSHES[key]);
      event.preventDefault();
    });
    for (const end of ['pointerup', 'pointercancel', 'lostpointercapture']) {
      button.addEventListener(end, () => {
        button.classList.remove('held');
        release(id);
      });
    }
    button.addEventListener('contextmenu', (event) => event.preventDefault());   // a long touch
  }
  window.addEventListener('blur', () => releaseAll(false));
  document.addEventListener('visibilitychange', () => { if (document.hidden) releaseAll(false); });
  window.addEventListener('pagehide', () => releaseAll(true));
  window.addEventListener('resize', fit);
  fit();
  connect();
})();
