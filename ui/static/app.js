// The teachbot page: talk to the assistant (push-to-talk or typed), follow the conversation and
// the instruction graph live, watch the robot's camera and state, latch its e-stop, and manage
// the task library. Everything goes through the page's server (`teachbot ui`): its /api routes
// and two WebSockets, /ws (JSON messages: event, graph, robot, status, error) and /ws/camera
// (one JPEG frame per binary message), open while "show the camera" is on (`?camera=off` starts
// with it off).
//
// `window.teachbot` holds what the page measured (for the browser tests and bench/ui_bench.py):
// `pushes` (one {press, opened, release, speechEnd, replyShown, reply, transcript, seconds,
// rateHz} per push-to-talk; times on the page's clock, Date.now() ms),
// `events` (one {seq, kind, time, shown} per event shown, epoch s), `currents` (one {id, source,
// shown} each time the graph's highlighted vertex changes), `frames` (camera frames shown) and
// `fps`; `sendRecording(wav)` sends a WAV as a push-to-talk recording does.

import {Recorder, microphoneError} from "./audio.js";
import {Link, RequestError, request} from "./connection.js";
import {GraphView} from "./graph.js";

const $ = (id) => document.getElementById(id);
const REPLY_WAIT_MS = 15000;  // how long a reply may take to come as an event before it is shown from the answer
const FPS_WINDOW_MS = 2000;

const measured = {pushes: [], events: [], currents: [], frames: 0, fps: 0, spoken: 0, sendRecording};
window.teachbot = measured;

// -- errors -------------------------------------------------------------------------------------
// Conditions (the assistant is down, the page's server is gone...) stay until they clear; an
// action's error stays until the next action of that kind succeeds.
const errors = new Map();

function setError(key, message) {
  if (message) errors.set(key, message);
  else errors.delete(key);
  const box = $("error");
  box.replaceChildren(...[...errors.values()].map((text) => {
    const line = document.createElement("p");
    line.textContent = text;
    return line;
  }));
  box.hidden = errors.size === 0;
}

async function act(key, work) {
  try {
    const result = await work();
    setError(key, null);
    return result;
  } catch (error) {
    setError(key, error instanceof RequestError ? error.message : `${error.message || error}`);
    return null;
  }
}

// -- status and targets -------------------------------------------------------------------------
const status = {server: "connecting", assistant: null, robot: null, assistantName: null, robotName: null};

function showStatus() {
  const part = (what, name, state) => `${what} ${name || "(none)"}: ${state || "unknown"}`;
  $("status").textContent = [part("assistant", status.assistantName, status.assistant),
    part("robot", status.robotName, status.robot), `page server: ${status.server}`].join(" · ");
  document.body.dataset.assistant = status.assistant || "unknown";
  document.body.dataset.robot = status.robot || "unknown";
  document.body.dataset.server = status.server;
  setError("assistant", status.server === "connected" && status.assistant === "down"
    ? `The assistant ${status.assistantName ? `"${status.assistantName}" ` : ""}is not running: start it with teachbot daemon. The page reconnects by itself when it is back.`
    : null);
  setError("robot", status.server === "connected" && status.robot === "down"
    ? `The robot ${status.robotName ? `"${status.robotName}" ` : ""}cannot be reached: start it with teachbot sim. The page reconnects by itself when it is back.`
    : null);
}

function fillSelect(select, names, chosen) {
  const all = [...new Set([...(names || []), ...(chosen ? [chosen] : [])])].sort();
  const same = select.options.length === all.length && all.every((n, i) => select.options[i].value === n);
  if (!same) {
    select.replaceChildren(...all.map((name) => new Option(name, name)));
  }
  if (chosen) select.value = chosen;
  select.disabled = all.length === 0;
}

function applyTargets(targets) {
  if (!targets) return;
  status.assistantName = targets.assistant;
  status.robotName = targets.robot;
  fillSelect($("assistant-select"), targets.assistants, targets.assistant);
  fillSelect($("robot-select"), targets.robots, targets.robot);
  showStatus();
}

function applyStatus(message) {
  const wasUp = status.assistant === "up";
  status.assistant = message.assistant;
  status.robot = message.robot;
  fillSelect($("assistant-select"), message.assistants, status.assistantName);
  fillSelect($("robot-select"), message.robots, status.robotName);
  if ("assistant_name" in message) status.assistantName = message.assistant_name;
  if ("robot_name" in message) status.robotName = message.robot_name;
  showStatus();
  if (!wasUp && status.assistant === "up") {
    refreshGraph();
    refreshTasks();
  }
}

async function select(what, name) {
  const targets = await act("select", () => request("POST", "/api/select", {[what]: name}));
  applyTargets(targets);
  if (what === "robot" && camera) {  // a new link shows the new robot
    watchCamera(false);
    watchCamera(true);
  }
  refreshGraph();
  refreshTasks();
}

// -- the conversation ---------------------------------------------------------------------------
const replyWaiters = [];  // {text, since, resolve}: a push-to-talk waiting for its reply in the page

function line(kind, speaker, text) {
  const item = document.createElement("li");
  item.className = kind;
  if (speaker) {
    const who = document.createElement("span");
    who.className = "who";
    who.textContent = speaker;
    item.append(who, " ");
  }
  const body = document.createElement("span");
  body.className = "text";
  body.textContent = text;
  item.append(body);
  return item;
}

function choiceButtons(choices) {
  const group = document.createElement("div");
  group.className = "choices";
  group.setAttribute("role", "group");
  group.setAttribute("aria-label", "did you mean");
  for (const choice of choices) {
    const button = document.createElement("button");
    button.type = "button";
    button.className = "choice";
    button.textContent = choice;
    button.addEventListener("click", () => {
      for (const b of group.querySelectorAll("button")) b.disabled = true;
      instruct(choice);
    });
    group.append(button);
  }
  return group;
}

function describeHeard(event) {
  if (event.speech === false) return "(no speech)";
  return event.text || event.transcript || "";
}

function percent(value) {
  return value === null || value === undefined ? "no confidence" : `confidence ${Number(value).toFixed(2)}`;
}

/** The conversation line of one assistant event, or null for the kinds shown elsewhere. */
function eventLine(event) {
  switch (event.kind) {
    case "heard": {
      const item = line("user", "you:", describeHeard(event));
      const detail = [event.source, event.decoder, event.decoder ? percent(event.confidence) : null]
        .filter(Boolean).join(", ");
      if (detail) {
        const small = document.createElement("small");
        small.textContent = ` (${detail})`;
        item.append(small);
      }
      if (event.decoder) showHeard(event.transcript ?? event.text, event.decoder, event.confidence);
      return item;
    }
    case "reply": {
      const item = line("robot", "robot:", event.text);
      if (Array.isArray(event.choices) && event.choices.length) item.append(choiceButtons(event.choices));
      speak(event.text);
      return item;
    }
    case "said":
      speak(event.text);
      return line("said", "robot says:", event.text);
    case "resumed":
      return line("robot", "robot:", event.reply);
    case "state":
      return line("meta", null, event.graph
        ? `${event.correct ? "correcting" : "running"} ${event.task || "the task"}`
        : `back to ${event.state}${event.task ? ` (${event.task})` : ""}`);
    case "outcome":
      return line("meta", null, `${event.task || "the run"}: ${event.outcome}${event.reason ? ` (${event.reason})` : ""}`);
    case "error":
      return line("failure", "error:", event.count
        ? `${event.count} queries refused on ${event.key}, the last: ${event.error}` : event.error);
    default:
      return null;  // graph and step: the graph shows them
  }
}

function showEvent(event) {
  const item = eventLine(event);
  if (item) {
    const shown = Date.now();
    item.dataset.kind = event.kind;
    if (event.seq !== undefined) item.dataset.seq = event.seq;
    item.dataset.shown = shown;
    const list = $("conversation");
    list.append(item);
    while (list.children.length > 500) list.firstElementChild.remove();
    list.scrollTop = list.scrollHeight;
    measured.events.push({seq: event.seq, kind: event.kind, time: event.time, shown: shown / 1000});
    if (event.kind === "reply") settleWaiters(event.text, shown);
  }
  if (["reply", "outcome", "state"].includes(event.kind)) refreshTasksSoon();
}

function settleWaiters(text, shown) {
  for (let i = replyWaiters.length - 1; i >= 0; i--) {
    if (replyWaiters[i].text === text) {
      replyWaiters[i].resolve(shown);
      replyWaiters.splice(i, 1);
    }
  }
}

/** When `text` is (or gets) shown as a reply after `since` (ms): resolves to that time. */
function replyShown(text, since) {
  for (const item of $("conversation").querySelectorAll("li[data-kind=reply]")) {
    if (Number(item.dataset.shown) >= since && item.querySelector(".text").textContent === text) {
      return Promise.resolve(Number(item.dataset.shown));
    }
  }
  return new Promise((resolve) => {
    const waiter = {text, resolve};
    replyWaiters.push(waiter);
    setTimeout(() => {  // no event came (the link is down): show the answer itself
      const at = replyWaiters.indexOf(waiter);
      if (at < 0) return;
      replyWaiters.splice(at, 1);
      showEvent({kind: "reply", text});
      resolve(Date.now());
    }, REPLY_WAIT_MS);
  });
}

function showHeard(transcript, decoder, confidence) {
  $("heard").textContent = transcript
    ? `heard: “${transcript}” (${decoder || "no decoder"}, ${percent(confidence)})`
    : "heard: nothing (no speech in the recording)";
}

// -- speaking replies ---------------------------------------------------------------------------
let speaking = Promise.resolve();

function speak(text) {
  if (!text || !$("speak-replies").checked) return;
  speaking = speaking.then(async () => {
    const response = await fetch(`/api/speech?text=${encodeURIComponent(text)}`);
    if (!response.ok) {
      let message = `${response.status} ${response.statusText}`;
      try { message = (await response.json()).error || message; } catch (error) { /* not JSON */ }
      throw new Error(`could not play the reply: ${message}`);
    }
    const url = URL.createObjectURL(await response.blob());
    const audio = new Audio(url);
    await new Promise((resolve) => {
      audio.onended = audio.onerror = resolve;
      audio.play().then(() => { measured.spoken += 1; }, resolve);
    });
    URL.revokeObjectURL(url);
    setError("speech", null);
  }).catch((error) => setError("speech", error.message));
}

// -- talking --------------------------------------------------------------------------------------
async function instruct(text) {
  const reply = await act("instruct", () => request("POST", "/api/instruct", {text}));
  return reply;
}

/** Sends a recording to the assistant and shows what it heard; its Reply, or null. */
async function sendRecording(wav) {
  const reply = await act("audio", () => request("POST", "/api/audio", wav).catch((error) => {
    if (error.status === 413) throw new RequestError(`the recording is too big: ${error.message}`, 413);
    throw error;
  }));
  if (reply) showHeard(reply.transcript, reply.decoder, reply.confidence);
  else $("heard").textContent = "";
  return reply;
}

const recorder = new Recorder({
  onLevel: (rms) => {
    const db = 20 * Math.log10(Math.max(rms, 1e-6));
    $("level").value = Math.min(1, Math.max(0, (db + 60) / 60));
  },
  onLimit: (seconds) => {
    setError("audio", `the recording is too big: the limit is 16 MiB, about ${Math.floor(seconds)} s at this rate; release the button and speak a shorter instruction`);
  },
});
let pressing = null;  // the start of the recording in progress, while the button is held
let pressed = null;  // when it was pressed (ms)

function pressTalk() {
  if (pressing) return;
  $("ptt").classList.add("recording");
  $("ptt").setAttribute("aria-pressed", "true");
  $("heard").textContent = "listening…";
  setError("audio", null);
  pressed = Date.now();
  pressing = recorder.start().then(() => true, (error) => {
    setError("microphone", microphoneError(error));
    return false;
  });
}

async function releaseTalk() {
  if (!pressing) return;
  const started = pressing;
  pressing = null;
  $("ptt").classList.remove("recording");
  $("ptt").setAttribute("aria-pressed", "false");
  const ok = await started;
  const release = Date.now();
  const limited = !recorder.recording && errors.has("audio");
  const recording = recorder.stop();
  $("level").value = 0;
  if (!ok) {
    $("heard").textContent = "";
    return;
  }
  setError("microphone", null);
  if (limited) {
    $("heard").textContent = "";
    return;
  }
  $("heard").textContent = `sending ${recording.seconds.toFixed(1)} s at ${recording.rateHz} Hz…`;
  const push = {press: pressed, opened: recording.opened, release, speechEnd: recording.speechEnd, seconds: recording.seconds, rateHz: recording.rateHz,
    replyShown: null, reply: null, transcript: null};
  const reply = await sendRecording(recording.wav);
  if (!reply) return;
  push.reply = reply.reply;
  push.transcript = reply.transcript;
  push.replyShown = await replyShown(reply.reply, release);
  measured.pushes.push(push);
}

function typingTarget(target) {
  if (!target || target === document.body || target.id === "ptt") return false;
  return target.matches("input, textarea, select, button, [contenteditable]");
}

function wireTalking() {
  const ptt = $("ptt");
  ptt.addEventListener("pointerdown", (event) => {
    if (event.button !== 0) return;
    ptt.setPointerCapture(event.pointerId);
    pressTalk();
  });
  ptt.addEventListener("pointerup", releaseTalk);
  ptt.addEventListener("pointercancel", releaseTalk);
  ptt.addEventListener("contextmenu", (event) => event.preventDefault());
  document.addEventListener("keydown", (event) => {
    if (event.key === "Escape") {
      latch();
      return;
    }
    if (event.code !== "Space" || typingTarget(event.target)) return;
    event.preventDefault();
    if (!event.repeat) pressTalk();
  });
  document.addEventListener("keyup", (event) => {
    if (event.code !== "Space" || typingTarget(event.target)) return;
    event.preventDefault();
    releaseTalk();
  });
  window.addEventListener("blur", releaseTalk);
  $("text-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    const text = $("text").value.trim();
    if (!text) return;
    $("send").disabled = true;
    const reply = await instruct(text);
    $("send").disabled = false;
    if (reply) $("text").value = "";
    $("text").focus();
  });
}

// -- the e-stop ---------------------------------------------------------------------------------
function showEstop(latched) {
  const button = $("estop");
  button.setAttribute("aria-pressed", latched ? "true" : "false");
  button.classList.toggle("latched", latched);
  button.textContent = latched ? "E-STOP LATCHED" : "E-STOP";
  document.body.dataset.estop = latched ? "latched" : "released";
}

async function latch() {
  const answer = await act("estop", () => request("POST", "/api/stop", {}));
  if (answer) showEstop(answer.estop);
}

async function release() {
  const answer = await act("estop", () => request("POST", "/api/release", {}));
  if (answer) showEstop(answer.estop);
}

// -- the graph ----------------------------------------------------------------------------------
let graphView;

function showGraph(message) {
  const reply = message.graph || {};
  const running = reply.run_state === "ended" ? "the run ended" : reply.run_state === "stopping" ? "stopping" : "running";
  const caption = [reply.task, reply.source === "run" ? running : reply.state]
    .filter(Boolean).join(" · ");
  $("graph-caption").textContent = caption ? `— ${caption}` : "";
  try {
    const current = graphView.show(message.svg);
    if ((current || "") !== $("graph").dataset.current) {
      measured.currents.push({id: current, source: reply.source || null, shown: Date.now() / 1000});
    }
    $("graph").dataset.current = current || "";
    $("graph").dataset.source = reply.source || "";
    setError("graph", null);
  } catch (error) {
    setError("graph", `the graph could not be shown: ${error.message}`);
  }
}

async function refreshGraph() {
  const data = await act("graph", () => request("GET", "/api/graph"));
  if (data) showGraph(data);
}

// -- the robot ----------------------------------------------------------------------------------
function degrees(rad) {
  return Math.round(rad * 180 / Math.PI);
}

function showRobot(message) {
  const state = message.state || {};
  const pose = state.pose;
  if (pose) {
    $("pose").textContent = `x ${pose.x.toFixed(2)} m, y ${pose.y.toFixed(2)} m, θ ${degrees(pose.theta)}°`;
  }
  const marks = Array.isArray(message.landmarks) ? message.landmarks
    : (message.landmarks && message.landmarks.landmarks) || [];
  const ids = marks.map((m) => (typeof m === "object" ? m.id : m)).filter((id) => id !== undefined);
  const parts = [state.estop ? "e-stop latched" : state.moving ? "moving" : "still"];
  parts.push(ids.length ? `sees landmark${ids.length > 1 ? "s" : ""} ${ids.join(", ")}` : "sees no landmark");
  $("robot-state").textContent = parts.join(" · ");
  if ("estop" in state) showEstop(state.estop);
}

const frameTimes = [];
let frameUrl = null;
let camera = null;

function showFrame(blob) {
  const url = URL.createObjectURL(blob);
  const img = $("camera");
  const old = frameUrl;
  frameUrl = url;
  img.src = url;
  if (old) URL.revokeObjectURL(old);
  measured.frames += 1;
  img.dataset.frames = measured.frames;
  const now = performance.now();
  frameTimes.push(now);
  while (frameTimes.length && frameTimes[0] < now - FPS_WINDOW_MS) frameTimes.shift();
  setError("camera", null);
}

function showFps() {
  const now = performance.now();
  while (frameTimes.length && frameTimes[0] < now - FPS_WINDOW_MS) frameTimes.shift();
  const fps = frameTimes.length > 1
    ? (frameTimes.length - 1) / ((frameTimes[frameTimes.length - 1] - frameTimes[0]) / 1000)
    : 0;
  measured.fps = fps;
  $("fps").textContent = `${fps.toFixed(1)} frames/s`;
}

// -- the task library ---------------------------------------------------------------------------
let chosenTask = null;
let tasksTimer = null;
let deleteArmed = null;

const taskPath = (name) => `/api/tasks/${encodeURIComponent(name)}`;

async function refreshTasks() {
  const data = await act("tasks", () => request("GET", "/api/tasks"));
  if (!data) return;
  const list = $("tasks");
  list.replaceChildren(...data.tasks.map((name) => {
    const item = document.createElement("li");
    const button = document.createElement("button");
    button.type = "button";
    button.className = "task";
    button.dataset.name = name;
    button.textContent = name;
    button.setAttribute("aria-pressed", name === chosenTask ? "true" : "false");
    button.addEventListener("click", () => showTask(name));
    item.append(button);
    return item;
  }));
  if (!data.tasks.length) {
    const item = document.createElement("li");
    item.className = "empty";
    item.textContent = "no saved tasks yet: teach one and say save as NAME";
    list.append(item);
  }
  if (chosenTask && !data.tasks.includes(chosenTask)) hideTask();
}

function refreshTasksSoon() {
  clearTimeout(tasksTimer);
  tasksTimer = setTimeout(refreshTasks, 300);
}

function hideTask() {
  chosenTask = null;
  $("task-view").hidden = true;
}

async function showTask(name) {
  const data = await act("task", () => request("GET", taskPath(name)));
  if (!data) return;
  chosenTask = data.name || name;
  for (const button of $("tasks").querySelectorAll("button.task")) {
    button.setAttribute("aria-pressed", button.dataset.name === chosenTask ? "true" : "false");
  }
  $("task-view").hidden = false;
  $("task-name").textContent = chosenTask;
  $("task-description").textContent = data.description || "(no description)";
  $("task-rename-to").value = chosenTask;
  const picture = $("task-picture");
  picture.replaceChildren();
  if (data.svg) {
    const svg = new DOMParser().parseFromString(data.svg, "image/svg+xml").documentElement;
    if (svg.nodeName === "svg") {
      svg.removeAttribute("height");
      svg.setAttribute("width", "100%");
      picture.append(document.importNode(svg, true));
    }
  }
  disarmDelete();
}

function disarmDelete() {
  clearTimeout(deleteArmed);
  deleteArmed = null;
  $("task-delete").textContent = "delete";
}

function wireLibrary() {
  $("task-run").addEventListener("click", () => {
    if (chosenTask) act("task", () => request("POST", `${taskPath(chosenTask)}/run`, {}));
  });
  $("task-correct").addEventListener("click", () => {
    if (chosenTask) act("task", () => request("POST", `${taskPath(chosenTask)}/correct`, {}));
  });
  $("task-delete").addEventListener("click", async () => {
    if (!chosenTask) return;
    if (deleteArmed === null) {  // the first press asks, the second (within 5 s) deletes
      $("task-delete").textContent = `really delete ${chosenTask}?`;
      deleteArmed = setTimeout(disarmDelete, 5000);
      return;
    }
    disarmDelete();
    const name = chosenTask;
    const done = await act("task", () => request("DELETE", taskPath(name)));
    if (done !== null) {
      hideTask();
      refreshTasks();
    }
  });
  $("rename-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    const to = $("task-rename-to").value.trim();
    if (!chosenTask || !to || to === chosenTask) return;
    const done = await act("task", () => request("POST", `${taskPath(chosenTask)}/rename`, {to}));
    if (done !== null) {
      await refreshTasks();
      showTask(to);
    }
  });
}

// -- the links to the server --------------------------------------------------------------------
function onMessage(message) {
  switch (message.type) {
    case "event": showEvent(message.event); break;
    case "graph": showGraph(message); break;
    case "robot": showRobot(message); break;
    case "status": applyStatus(message); break;
    case "error": setError("server", message.error); break;
    default: break;
  }
}

function connect() {
  new Link("/ws", {
    onOpen: async () => {
      status.server = "connected";
      setError("server", null);
      setError("link", null);
      showStatus();
      applyTargets(await act("targets", () => request("GET", "/api/targets")));
      refreshGraph();
      refreshTasks();
    },
    onMessage: (event) => {
      let message;
      try {
        message = JSON.parse(event.data);
      } catch (error) {
        return;
      }
      onMessage(message);
    },
    onDown: (retryMs) => {
      status.server = "disconnected";
      showStatus();
      setError("link", `The page's server (teachbot ui) does not answer; trying again in ${(retryMs / 1000).toFixed(1)} s.`);
    },
  });
  if (new URLSearchParams(location.search).get("camera") === "off") $("camera-on").checked = false;
  watchCamera($("camera-on").checked);
  $("camera-on").addEventListener("change", (event) => watchCamera(event.target.checked));
  setInterval(showFps, 250);
}

/** Opens (or closes) the camera's WebSocket: the server polls the robot's camera only while
 * someone watches. */
function watchCamera(on) {
  if (!on) {
    if (camera) camera.close();
    camera = null;
    frameTimes.length = 0;
    setError("camera", null);
    $("camera").removeAttribute("src");
    $("camera").hidden = true;
    if (frameUrl) URL.revokeObjectURL(frameUrl);
    frameUrl = null;
    return;
  }
  if (camera) return;
  $("camera").hidden = false;
  camera = new Link("/ws/camera", {
    binary: true,
    onMessage: (event) => {
      if (typeof event.data === "string") {
        try {
          const message = JSON.parse(event.data);
          if (message.type === "error") setError("camera", `camera: ${message.error}`);
        } catch (error) { /* not JSON: ignored */ }
        return;
      }
      showFrame(event.data);
    },
  });
}

function start() {
  graphView = new GraphView($("graph"), {zoomIn: $("zoom-in"), zoomOut: $("zoom-out"), zoomFit: $("zoom-fit")});
  wireTalking();
  wireLibrary();
  $("estop").addEventListener("click", latch);
  $("release").addEventListener("click", release);
  $("assistant-select").addEventListener("change", (event) => select("assistant", event.target.value));
  $("robot-select").addEventListener("change", (event) => select("robot", event.target.value));
  $("speak-replies").addEventListener("change", (event) => {
    if (event.target.checked) speak("I will speak my replies.");
  });
  showStatus();
  connect();
  document.body.dataset.ready = "true";
}

start();
