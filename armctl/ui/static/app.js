// armctl ui: draws the snapshots the server sends and sends back what the mouse and keys do.
// No kinematics here: every pose arrives as link segments computed by armctl.kinematics.
"use strict";

const METHODS = ["transpose", "pinv", "dls", "sdls"];
const AVOIDANCE = ["constraint", "nullspace", "none"];
const KEYMAP = { ArrowUp: "up", ArrowDown: "down", ArrowLeft: "left", ArrowRight: "right",
  " ": " ", "+": "+", "=": "+", "-": "-", "_": "-", "[": "[", "]": "]" };
const LETTERS = "wasdhmotq";
const PICK_PX = 14;   // a joint within this many pixels of the mouse is under it
const CLICK_PX = 4;   // a press that moves less than this is a click (lock), not a drag

const params = new URLSearchParams(location.search);
const token = params.get("token");
const canvas = document.getElementById("view");
const ctx = canvas.getContext("2d");
const $ = (id) => document.getElementById(id);

const ui = window.armctl = {
  id: null, desc: null, state: null, mode: "drive", frames: 0, fps: 0, sent: 0,
  selected: -1, adding: false, saveWanted: 0, savedSeen: 0,
  view: { cx: 400, cy: 320, k: 1000, bx: 0, by: 0 },
};

// --- the connection ------------------------------------------------------------------------

const wsUrl = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws` +
  (token ? `?token=${encodeURIComponent(token)}` : "");
const ws = new WebSocket(wsUrl);
ui.ws = ws;

function send(msg) {
  if (ws.readyState === WebSocket.OPEN) { ws.send(JSON.stringify(msg)); ui.sent++; }
}
ui.send = send;

ws.onmessage = (ev) => {
  const msg = JSON.parse(ev.data);
  if (msg.type === "hello") { ui.id = msg.id; ui.desc = msg.description; fillSelects(); return; }
  ui.state = msg;
  onState(msg);
};
ws.onclose = () => { $("role").textContent = "disconnected"; };

window.addEventListener("pagehide", () => {
  send({ type: "bye" });
  ws.close(1000, "tab closed");
});

function isController() { return ui.state && ui.state.roles.controller === ui.id; }

// --- world <-> screen ----------------------------------------------------------------------

function scene() {
  // what the canvas shows: the live arm or the A2 scene
  if (!ui.state || !ui.desc) return null;
  if (ui.mode === "teach") {
    const t = ui.state.teach;
    return { arm: t.arm, obstacles: t.obstacles, pose: t.pose, locks: t.locks, margin: t.margin };
  }
  const l = ui.state.live;
  return { arm: ui.desc.arm, obstacles: ui.desc.obstacles, pose: l.present_pose,
    command: l.command_pose, locks: l.locks, margin: ui.desc.margin };
}

function fit(sc) {
  const r = sc.arm.reach * 1.15;
  const v = ui.view;
  v.cx = canvas.width / 2; v.cy = canvas.height / 2;
  v.k = Math.min(canvas.width, canvas.height) / (2 * r);
  v.bx = sc.arm.base[0]; v.by = sc.arm.base[1];
}
function toScreen(x, y) {
  const v = ui.view;
  return [v.cx + (x - v.bx) * v.k, v.cy - (y - v.by) * v.k];
}
function toWorld(px, py) {
  const v = ui.view;
  return [v.bx + (px - v.cx) / v.k, v.by - (py - v.cy) / v.k];
}
ui.toScreen = toScreen; ui.toWorld = toWorld;

// --- drawing -------------------------------------------------------------------------------

function niceLength(maxMetres) {
  const steps = [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5];
  let best = steps[0];
  for (const s of steps) if (s <= maxMetres) best = s;
  return best;
}

function drawScaleBar() {
  const len = niceLength(150 / ui.view.k);
  const px = len * ui.view.k;
  const x0 = 16, y0 = canvas.height - 18;
  ctx.strokeStyle = "#222"; ctx.lineWidth = 3;
  ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x0 + px, y0);
  ctx.moveTo(x0, y0 - 6); ctx.lineTo(x0, y0 + 6); ctx.moveTo(x0 + px, y0 - 6);
  ctx.lineTo(x0 + px, y0 + 6); ctx.stroke();
  ctx.fillStyle = "#222"; ctx.font = "13px sans-serif";
  ctx.fillText(len >= 1 ? `${len} m` : `${Math.round(len * 1000)} mm`, x0 + px + 8, y0 + 4);
}

function drawReach(arm) {
  const [bx, by] = toScreen(arm.base[0], arm.base[1]);
  ctx.fillStyle = "rgba(60, 160, 80, 0.08)";
  ctx.beginPath();
  ctx.arc(bx, by, arm.reach * ui.view.k, 0, 2 * Math.PI);
  if (arm.inner > 0) ctx.arc(bx, by, arm.inner * ui.view.k, 0, 2 * Math.PI, true);
  ctx.fill();
  ctx.strokeStyle = "rgba(60, 160, 80, 0.5)"; ctx.setLineDash([4, 4]); ctx.lineWidth = 1;
  ctx.beginPath(); ctx.arc(bx, by, arm.reach * ui.view.k, 0, 2 * Math.PI); ctx.stroke();
  ctx.setLineDash([]);
}

function drawObstacles(obstacles, margin, editable) {
  const k = ui.view.k;
  obstacles.forEach((ob, i) => {
    const sel = editable && i === ui.selected;
    ctx.fillStyle = sel ? "rgba(200, 90, 0, 0.55)" : "rgba(120, 120, 120, 0.5)";
    ctx.strokeStyle = "rgba(200, 60, 0, 0.7)"; ctx.setLineDash([5, 4]); ctx.lineWidth = 1;
    if (ob.kind === "circle") {
      const [x, y] = toScreen(ob.center[0], ob.center[1]);
      ctx.beginPath(); ctx.arc(x, y, ob.radius * k, 0, 2 * Math.PI); ctx.fill();
      ctx.beginPath(); ctx.arc(x, y, (ob.radius + margin) * k, 0, 2 * Math.PI); ctx.stroke();
    } else if (ob.kind === "segment") {
      const [x0, y0] = toScreen(ob.from[0], ob.from[1]);
      const [x1, y1] = toScreen(ob.to[0], ob.to[1]);
      ctx.setLineDash([]); ctx.lineCap = "round";
      ctx.strokeStyle = "rgba(120,120,120,0.7)"; ctx.lineWidth = Math.max(2, 2 * ob.radius * k);
      ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
      ctx.strokeStyle = "rgba(200, 60, 0, 0.5)"; ctx.lineWidth = 2 * (ob.radius + margin) * k;
      ctx.globalAlpha = 0.25; ctx.stroke(); ctx.globalAlpha = 1;
    } else {
      // a half-plane: shade the blocked side of its line across the canvas
      const [px, py] = toScreen(ob.point[0], ob.point[1]);
      const nx = ob.normal[0], ny = -ob.normal[1];   // screen y points down
      const far = 4 * Math.max(canvas.width, canvas.height);
      const tx = -ny, ty = nx;
      ctx.beginPath();
      ctx.moveTo(px + tx * far, py + ty * far); ctx.lineTo(px - tx * far, py - ty * far);
      ctx.lineTo(px - tx * far - nx * far, py - ty * far - ny * far);
      ctx.lineTo(px + tx * far - nx * far, py + ty * far - ny * far);
      ctx.fill();
      const m = margin * k;
      ctx.beginPath();
      ctx.moveTo(px + tx * far + nx * m, py + ty * far + ny * m);
      ctx.lineTo(px - tx * far + nx * m, py - ty * far + ny * m); ctx.stroke();
    }
    ctx.setLineDash([]);
  });
}

function drawPose(pose, arm, style) {
  const k = ui.view.k;
  ctx.lineCap = "round";
  pose.forEach((seg, i) => {
    const [x0, y0] = toScreen(seg[0], seg[1]);
    const [x1, y1] = toScreen(seg[2], seg[3]);
    ctx.strokeStyle = style.color;
    ctx.lineWidth = style.thin ? 2 : Math.max(4, 2 * arm.links[i].radius * k);
    ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
  });
}

function drawJoints(pose, locks) {
  if (!pose.length) return;
  const [bx, by] = toScreen(pose[0][0], pose[0][1]);
  ctx.fillStyle = "#222"; ctx.fillRect(bx - 8, by - 8, 16, 16);   // the fixed base
  pose.forEach((seg, i) => {
    const [x, y] = toScreen(seg[2], seg[3]);
    if (locks.includes(i)) {
      ctx.fillStyle = "#c00"; ctx.fillRect(x - 7, y - 7, 14, 14);
    } else {
      ctx.fillStyle = "#fff"; ctx.strokeStyle = "#135"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.arc(x, y, 6, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    }
  });
}

function drawCross(p, color) {
  const [x, y] = toScreen(p[0], p[1]);
  ctx.strokeStyle = color; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(x - 9, y - 9); ctx.lineTo(x + 9, y + 9);
  ctx.moveTo(x - 9, y + 9); ctx.lineTo(x + 9, y - 9); ctx.stroke();
}

function drawPath(points) {
  if (!points || points.length === 0) return;
  ctx.strokeStyle = "rgba(130, 0, 160, 0.8)"; ctx.setLineDash([6, 4]); ctx.lineWidth = 2;
  ctx.beginPath();
  points.forEach((p, i) => {
    const [x, y] = toScreen(p[0], p[1]);
    if (i === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
  });
  ctx.stroke(); ctx.setLineDash([]);
}

function draw() {
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const sc = scene();
  if (!sc) return;
  fit(sc);
  drawReach(sc.arm);
  drawObstacles(sc.obstacles, sc.margin, ui.mode === "teach");
  if (ui.mode === "drive") {
    const l = ui.state.live;
    drawPath([l.present_pose[l.present_pose.length - 1].slice(2), ...l.path]);
    drawPose(l.present_pose, sc.arm, { color: "#1f4e8c" });
    drawPose(l.command_pose, sc.arm, { color: "#e08000", thin: true });
    drawJoints(l.present_pose, l.locks);
    for (const t of l.targets) if (t.position) drawCross(t.position, "#0a0");
  } else {
    const t = ui.state.teach;
    drawPose(t.pose, sc.arm, { color: "#1f4e8c" });
    drawJoints(t.pose, t.locks);
    if (t.drag) drawCross(t.drag.position, "#0a0");
  }
  drawScaleBar();
}

// --- the page's numbers --------------------------------------------------------------------

function mm(v) { return v === null || v === undefined ? "-" : (v * 1000).toFixed(1) + " mm"; }

function onState(s) {
  const sc = scene();
  if (sc) fit(sc);  // the mouse maps through the view at once, not only after the next frame
  const ctl = isController();
  $("role").textContent = ctl ? `controlling (tab ${ui.id}); ${s.roles.viewers} watching`
    : `watching: tab ${s.roles.controller ?? "none"} controls`;
  $("take").hidden = ctl || s.roles.controller !== null;
  for (const id of ["hold", "resume", "home", "torque", "d-method", "d-avoid", "d-damping"]) {
    $(id).disabled = !ctl;
  }
  const l = s.live;
  const t = s.teach;
  if (l) {
    $("torque").textContent = l.torque ? "Torque off" : "Torque on";
    const lines = ui.mode === "drive" ? [
      `target  (${l.tip_target[0].toFixed(3)}, ${l.tip_target[1].toFixed(3)}) m`,
      `error   ${mm(l.error)}`,
      `clear   ${l.clearance === null ? "(no obstacles)" : mm(l.clearance)}`,
      `loop    ${(l.rate_hz ?? 0).toFixed(1)} Hz, worst ${(l.worst_ms ?? 0).toFixed(2)} ms`,
      `        ${l.overruns ?? 0} overruns, ${l.bus_bound ?? 0} bus-bound, ${l.stalled ?? 0} stalled, ${l.cycles ?? 0} cycles`,
      `ik      ${l.method}, λ ${l.damping}, avoid ${l.avoidance}`,
      `step    ${l.step_mm} mm   torque ${l.torque ? "on" : "OFF"}  ${l.held ? "HOLD" : "moving"}`,
    ] : [
      `status  ${t.status}, ${t.iterations} iterations`,
      `error   ${mm(t.error)}`,
      `clear   ${t.clearance === null ? "(no obstacles)" : mm(t.clearance)}`,
      `ik      ${t.method}, λ ${t.damping}, avoid ${t.avoidance}`,
    ];
    lines.push(`page    ${ui.fps.toFixed(0)} frames/s`);
    $("numbers").textContent = lines.join("\n");
    $("servos").textContent = l.servos.join("\n");
    $("servos").className = l.servo_errors ? "bad" : "";
    syncSelect("d-method", l.method); syncSelect("d-avoid", l.avoidance);
    syncNumber("d-damping", l.damping);
    $("message").textContent = ui.mode === "drive" ? l.message : t.message;
  }
  if (t) {
    syncSelect("t-method", t.method); syncSelect("t-avoid", t.avoidance);
    syncNumber("t-damping", t.damping); syncNumber("t-margin", t.margin);
    $("t-run").textContent = t.running ? "Pause" : "Run";
    if (t.saved && t.saved.n !== ui.savedSeen) {
      ui.savedSeen = t.saved.n;
      if (ui.saveWanted) { ui.saveWanted = 0; download(t.saved.name, t.saved.text); }
    }
  }
  if (s.stopped) {
    $("stopped").hidden = false;
    $("stopped").textContent = `Stopped: ${s.stopped}. The arm is in its on_exit state ` +
      `(${ui.desc ? ui.desc.on_exit : "hold"}); armctl ui has ended.`;
  }
}

function fillSelects() {
  for (const [id, values] of [["d-method", METHODS], ["t-method", METHODS],
    ["d-avoid", AVOIDANCE], ["t-avoid", AVOIDANCE]]) {
    $(id).innerHTML = values.map((v) => `<option>${v}</option>`).join("");
  }
}
function syncSelect(id, v) { if (document.activeElement !== $(id)) $(id).value = v; }
function syncNumber(id, v) { if (document.activeElement !== $(id)) $(id).value = v; }

function download(name, text) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(new Blob([text], { type: "text/plain" }));
  a.download = name; a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

// --- the mouse -----------------------------------------------------------------------------

let press = null;  // {x, y, link, obstacle, moved}

function canvasXY(ev) {
  const r = canvas.getBoundingClientRect();
  return [(ev.clientX - r.left) * canvas.width / r.width,
    (ev.clientY - r.top) * canvas.height / r.height];
}

function jointAt(px, py) {
  const sc = scene();
  if (!sc) return -1;
  let best = -1, bestD = PICK_PX;
  sc.pose.forEach((seg, i) => {
    const [x, y] = toScreen(seg[2], seg[3]);
    const d = Math.hypot(x - px, y - py);
    if (d <= bestD) { best = i; bestD = d; }
  });
  return best;
}

function obstacleAt(px, py) {
  if (ui.mode !== "teach") return -1;
  const [x, y] = toWorld(px, py);
  const obs = ui.state.teach.obstacles;
  for (let i = obs.length - 1; i >= 0; i--) {
    const o = obs[i];
    if (o.kind === "circle" && Math.hypot(o.center[0] - x, o.center[1] - y) <= o.radius) return i;
  }
  return -1;
}

function sendDrag(link, px, py) {
  const [x, y] = toWorld(px, py);
  if (ui.mode === "teach") send({ type: "teach_drag", link, x, y });
  else send({ type: "drag", link, x, y, t: Date.now() });
}

canvas.addEventListener("mousedown", (ev) => {
  if (!ui.state || !isController()) return;
  const [px, py] = canvasXY(ev);
  if (ui.mode === "teach" && ui.adding) {
    const [x, y] = toWorld(px, py);
    send({ type: "teach_add", x, y, r: Number($("t-radius").value) || 0.02 });
    ui.adding = false; $("t-add").classList.remove("on");
    ui.selected = ui.state.teach.obstacles.length;
    return;
  }
  const link = jointAt(px, py);
  const obstacle = link < 0 ? obstacleAt(px, py) : -1;
  press = { x: px, y: py, link, obstacle, moved: false };
  if (obstacle >= 0) { ui.selected = obstacle; return; }
  if (link < 0 && ui.mode === "drive") {
    // anywhere else: the tip's target goes there and follows the mouse
    press.link = ui.desc.arm.links.length - 1;
    press.moved = true;
    sendDrag(press.link, px, py);
  }
});

canvas.addEventListener("mousemove", (ev) => {
  if (!press) return;
  const [px, py] = canvasXY(ev);
  if (!press.moved && Math.hypot(px - press.x, py - press.y) < CLICK_PX) return;
  press.moved = true;
  if (press.obstacle >= 0) {
    const [x, y] = toWorld(px, py);
    send({ type: "teach_move", index: press.obstacle, x, y });
  } else if (press.link >= 0) {
    sendDrag(press.link, px, py);
  }
});

window.addEventListener("mouseup", () => {
  if (press && !press.moved && press.link >= 0 && press.obstacle < 0) {
    send({ type: ui.mode === "teach" ? "teach_lock" : "lock", link: press.link });
  }
  press = null;
});

canvas.addEventListener("wheel", (ev) => {
  if (ui.mode !== "teach" || !isController()) return;
  const [px, py] = canvasXY(ev);
  const i = obstacleAt(px, py);
  if (i < 0) return;
  ev.preventDefault();
  const o = ui.state.teach.obstacles[i];
  const r = Math.max(0.002, o.radius * (ev.deltaY < 0 ? 1.1 : 1 / 1.1));
  ui.selected = i;
  send({ type: "teach_move", index: i, x: o.center[0], y: o.center[1], r });
}, { passive: false });

// --- keys and buttons ----------------------------------------------------------------------

document.addEventListener("keydown", (ev) => {
  const tag = (ev.target.tagName || "").toLowerCase();
  if (tag === "input" || tag === "select" || ev.ctrlKey || ev.metaKey || ev.altKey) return;
  if (ev.key === "Delete" && ui.mode === "teach" && ui.selected >= 0) {
    send({ type: "teach_delete", index: ui.selected }); ui.selected = -1; return;
  }
  let key = KEYMAP[ev.key];
  if (!key && ev.key.length === 1 && LETTERS.includes(ev.key.toLowerCase())) {
    key = ev.key.toLowerCase();
  }
  if (!key) return;
  ev.preventDefault();
  if (key === "q") { stop("q pressed in the browser"); return; }
  if (isController()) send({ type: "key", key });
});

function stop(why) { send({ type: "stop", why }); }
$("stop").onclick = () => stop("Stop pressed in the browser");
$("hold").onclick = () => send({ type: "hold" });
$("resume").onclick = () => send({ type: "resume" });
$("home").onclick = () => send({ type: "home" });
$("torque").onclick = () => send({ type: "torque", on: !(ui.state && ui.state.live.torque) });
$("take").onclick = () => send({ type: "control" });
$("d-method").onchange = (e) => send({ type: "settings", method: e.target.value });
$("d-avoid").onchange = (e) => send({ type: "settings", avoidance: e.target.value });
$("d-damping").onchange = (e) => send({ type: "settings", damping: Number(e.target.value) });
$("t-method").onchange = (e) => send({ type: "teach_settings", method: e.target.value });
$("t-avoid").onchange = (e) => send({ type: "teach_settings", avoidance: e.target.value });
$("t-damping").onchange = (e) => send({ type: "teach_settings", damping: Number(e.target.value) });
$("t-margin").onchange = (e) => send({ type: "teach_settings", margin: Number(e.target.value) });
$("t-run").onclick = () => send({ type: "teach_run", on: !ui.state.teach.running });
$("t-step").onclick = () => send({ type: "teach_step", n: 1 });
$("t-reset").onclick = () => send({ type: "teach_reset" });
$("t-add").onclick = () => { ui.adding = !ui.adding; $("t-add").classList.toggle("on", ui.adding); };
$("t-delete").onclick = () => {
  if (ui.selected >= 0) send({ type: "teach_delete", index: ui.selected });
  ui.selected = -1;
};
$("t-radius").onchange = (e) => {
  const o = ui.selected >= 0 && ui.state.teach.obstacles[ui.selected];
  if (o && o.kind === "circle") {
    send({ type: "teach_move", index: ui.selected, x: o.center[0], y: o.center[1],
      r: Number(e.target.value) });
  }
};
$("t-load").onchange = (e) => {
  const f = e.target.files[0];
  if (!f) return;
  if (f.size > 1e6) {  // the server takes 4 MB messages at most; no scene is that big
    $("message").textContent = `${f.name}: ${f.size} bytes is too big for a scene`;
    e.target.value = "";
    return;
  }
  f.text().then((text) => send({ type: "teach_load", name: f.name, text }));
  e.target.value = "";
};
$("t-save-a2").onclick = () => { ui.saveWanted = 1; send({ type: "teach_save", kind: "a2" }); };
$("t-save-problem").onclick = () => {
  ui.saveWanted = 1; send({ type: "teach_save", kind: "problem" });
};
$("png").onclick = () => {
  canvas.toBlob((blob) => {
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob); a.download = "armctl-ui.png"; a.click();
  });
};

function setMode(mode) {
  ui.mode = mode;
  $("mode-drive").classList.toggle("on", mode === "drive");
  $("mode-teach").classList.toggle("on", mode === "teach");
  $("drive-panel").hidden = mode !== "drive";
  $("teach-panel").hidden = mode !== "teach";
  const sc = scene();
  if (sc) fit(sc);
}
ui.setMode = setMode;
$("mode-drive").onclick = () => setMode("drive");
$("mode-teach").onclick = () => setMode("teach");

// --- the frame loop ------------------------------------------------------------------------

let fpsFrames = 0, fpsStart = performance.now();
function frame(now) {
  draw();
  ui.frames++; fpsFrames++;
  if (now - fpsStart >= 500) {
    ui.fps = fpsFrames * 1000 / (now - fpsStart); fpsFrames = 0; fpsStart = now;
  }
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
