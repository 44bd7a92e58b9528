// torc console: follows one cell over a websocket; actions are JSON POSTs.
"use strict";

const token = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
// What tests and benchmarks read: when each step's picture was on the page (Date.now() [ms]).
window.torc = { shown: {}, received: {}, prompt: null };

function withToken(url) {
  return token ? url + (url.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(token) : url;
}

async function getJson(url) {
  const r = await fetch(withToken(url));
  if (!r.ok) throw new Error(url + ": " + r.status + " " + (await r.text()));
  return r.json();
}

async function post(url, body) {
  const r = await fetch(url, {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-Torc-Token": token },
    body: JSON.stringify(body),
  });
  const text = await r.text();
  try { return JSON.parse(text); } catch { return { ok: false, error: text, reason: text }; }
}

function el(tag, text, cls) {
  const e = document.createElement(tag);
  if (text !== undefined) e.textContent = text;
  if (cls) e.className = cls;
  return e;
}

function uptime(s) {
  if (s === null || s === undefined) return "-";
  if (s < 60) return s.toFixed(0) + " s";
  if (s < 3600) return Math.floor(s / 60) + " min " + Math.floor(s % 60) + " s";
  return Math.floor(s / 3600) + " h " + Math.floor((s % 3600) / 60) + " min";
}

// ---------------------------------------------------------------- services and policy

function fillSelect(sel, values, keep) {
  const old = keep ? sel.value : null;
  sel.replaceChildren(...values.map((v) => { const o = el("option", v); o.value = v; return o; }));
  if (old && values.includes(old)) sel.value = old;
}

async function refreshServices() {
  let data;
  try { data = await getJson("/api/services"); } catch (e) { return; }
  const body = $("services").tBodies[0];
  body.replaceChildren(...data.services.map((s) => {
    const tr = el("tr");
    tr.dataset.service = s.service;
    tr.append(el("td", s.service), el("td", s.instance), el("td", uptime(s.uptime_s)));
    let health = s.error ? "error: " + s.error : (s.detail.ready === "no" ? "not ready: " +
      s.detail.why : "ok");
    if (s.detail.policy) health += ", active policy " + s.detail.policy;
    tr.append(el("td", health, s.error || s.detail.ready === "no" ? "err" : ""));
    return tr;
  }));
  $("active-policy").textContent = data.policy || "?";
  const policies = data.policies;
  if ($("policy-select").options.length !== policies.length) {
    fillSelect($("policy-select"), policies, true);
    fillSelect($("episode-policy"), ["(active)", ...policies], true);
  }
}

$("policy-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const out = await post("/api/policy", { policy: $("policy-select").value });
  $("policy-msg").textContent = out.ok
    ? "active policy " + out.policy + " (was " + out.previous + "), from the next step on"
    : "refused: " + out.error;
  $("policy-msg").className = out.ok ? "" : "bad";
  refreshServices();
});

$("episode-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const policy = $("episode-policy").value;
  const out = await post("/api/episode", {
    scene: $("scene-select").value,
    policy: policy === "(active)" ? "" : policy,
    seed: Number($("seed").value),
    max_picks: Number($("max-picks").value),
  });
  $("episode-msg").textContent = out.ok ? "episode " + out.episode_id + " running"
    : "refused: " + out.error;
  $("episode-msg").className = out.ok ? "" : "bad";
});

// ---------------------------------------------------------------- steps

function stepKey(row) { return row.episode_id + "/" + row.record.step; }

function showStep(row) {
  if (window.torc.prompt) return; // the open question keeps the image
  const r = row.record;
  const key = stepKey(row);
  const img = $("image");
  img.onload = () => { window.torc.shown[key] = Date.now(); };
  if (row.image) img.src = withToken(row.image); else img.removeAttribute("src");
  img.dataset.step = key;
  clearOverlay();
  $("caption").textContent = "episode " + row.episode_id + ", step " + r.step + ": policy " +
    r.policy + " chose object " + r.object_id + " (" + r.object_name + ") → " + r.outcome +
    "; target " + (r.target_visible ? "visible" : "hidden") + (r.detail ? "; " + r.detail : "");
}

function addHistory(row) {
  const r = row.record;
  const tr = el("tr");
  tr.dataset.step = stepKey(row);
  const per = Object.entries(r.service_s).map(([k, v]) => k + " " + v.toFixed(2)).join(", ");
  tr.append(el("td", row.episode_id), el("td", String(r.step)), el("td", r.policy),
    el("td", r.object_id + " " + r.object_name), el("td", r.outcome),
    el("td", r.target_visible ? "visible" : "hidden"), el("td", r.detail),
    el("td", r.step_s.toFixed(2)), el("td", per));
  tr.addEventListener("click", () => showStep(row));
  $("history").tBodies[0].prepend(tr);
}

function onStep(row) {
  window.torc.received[stepKey(row)] = Date.now();
  addHistory(row);
  showStep(row);
}

function showResult(res) {
  if (!res) return;
  $("result").textContent = res.ok
    ? "episode " + res.episode_id + " on " + res.scene + ": " +
      (res.success ? "SUCCESS" : "FAILURE") + " (" + res.reason + ") after " + res.picks +
      " picks, " + res.drops + " drops, " + res.total_s.toFixed(1) + " s\n" + res.detail
    : "episode " + res.episode_id + " failed: " + res.error;
  $("episode-msg").textContent = "";
}

// ---------------------------------------------------------------- HUMAN prompt

let labels = null; // {width, height, ids: Uint8Array|Uint16Array} of the open prompt
let hovered = 0;
let countdown = null;

function clearOverlay() {
  const c = $("overlay");
  c.getContext("2d").clearRect(0, 0, c.width, c.height);
  $("frame").classList.remove("choosing");
  $("tip").hidden = true;
}

function isCandidate(id) {
  const p = window.torc.prompt;
  return !!p && p.candidates.some((c) => c.object_id === id);
}

function drawOverlay() {
  if (!labels) return;
  const c = $("overlay");
  c.width = labels.width; c.height = labels.height;
  const ctx = c.getContext("2d");
  const img = ctx.createImageData(labels.width, labels.height);
  const px = img.data;
  for (let i = 0; i < labels.ids.length; i++) {
    const id = labels.ids[i];
    if (id === 0) continue;
    const on = id === hovered;
    if (isCandidate(id)) {
      px[4 * i] = 40; px[4 * i + 1] = 220; px[4 * i + 2] = 60; px[4 * i + 3] = on ? 150 : 70;
    } else if (on) {
      px[4 * i] = 220; px[4 * i + 1] = 40; px[4 * i + 2] = 40; px[4 * i + 3] = 110;
    }
  }
  ctx.putImageData(img, 0, 0);
}

function pixelOf(ev) {
  const img = $("image");
  const rect = img.getBoundingClientRect();
  return {
    x: Math.floor(((ev.clientX - rect.left) * img.naturalWidth) / rect.width),
    y: Math.floor(((ev.clientY - rect.top) * img.naturalHeight) / rect.height),
  };
}

function idAt(p) {
  if (!labels || p.x < 0 || p.y < 0 || p.x >= labels.width || p.y >= labels.height) return 0;
  return labels.ids[p.y * labels.width + p.x];
}

async function openPrompt(p) {
  window.torc.prompt = p;
  labels = null;
  hovered = 0;
  $("prompt").hidden = false;
  $("prompt-text").textContent = "Episode " + p.episode_id + ", step " + p.step +
    ": which object should the robot remove next? Target: " + p.target_description +
    " (object " + p.target_id + ", " + (p.target_visible ? "visible, no valid grasp" :
    "hidden") + "). Candidates: " + p.candidates.map((c) => c.object_id).join(", ") + ".";
  const img = $("image");
  img.onload = null;
  img.src = withToken(p.image);
  img.dataset.step = "prompt/" + p.prompt_id;
  $("frame").classList.add("choosing");
  $("caption").textContent = "step " + p.step + ": waiting for your choice";
  $("answer").textContent = "";
  clearInterval(countdown);
  countdown = setInterval(() => {
    const left = Math.max(0, p.deadline_unix_s - Date.now() / 1000);
    $("prompt-left").textContent = Math.round(left) + " s left";
    if (left === 0 && window.torc.prompt === p) {
      closePrompt();
      $("caption").textContent = "step " + p.step + ": nobody chose in time";
    }
  }, 500);
  const data = await getJson(p.labels);
  const raw = Uint8Array.from(atob(data.data), (ch) => ch.charCodeAt(0));
  labels = {
    width: data.width, height: data.height,
    ids: data.bytes_per_px === 2 ? new Uint16Array(raw.buffer) : raw,
  };
  if (window.torc.prompt === p) { $("frame").classList.add("choosing"); drawOverlay(); }
  window.torc.promptReady = p.prompt_id;
}

function closePrompt() {
  window.torc.prompt = null;
  labels = null;
  clearInterval(countdown);
  $("prompt").hidden = true;
  clearOverlay();
}

$("image").addEventListener("mousemove", (ev) => {
  const p = window.torc.prompt;
  if (!p || !labels) return;
  const id = idAt(pixelOf(ev));
  if (id !== hovered) { hovered = id; drawOverlay(); }
  const tip = $("tip");
  const why = id === 0 ? "background" : (p.objects[String(id)] || "");
  tip.textContent = id === 0 ? "background" : (isCandidate(id) ? "object " + id +
    ": click to remove it" : why || "object " + id);
  tip.hidden = false;
  const rect = $("frame").getBoundingClientRect();
  tip.style.left = ev.clientX - rect.left + 12 + "px";
  tip.style.top = ev.clientY - rect.top + 12 + "px";
});

$("image").addEventListener("mouseleave", () => { $("tip").hidden = true; });

$("image").addEventListener("click", async (ev) => {
  const p = window.torc.prompt;
  if (!p) return;
  const px = pixelOf(ev);
  const out = await post("/api/click", { prompt_id: p.prompt_id, x: px.x, y: px.y });
  const a = $("answer");
  a.textContent = out.accepted ? "object " + out.object_id + " chosen" : "refused: " + out.reason;
  a.className = out.accepted ? "accepted" : "refused";
  if (out.accepted) closePrompt();
});

// ---------------------------------------------------------------- the live feed

function handle(msg) {
  if (msg.type === "step") onStep(msg);
  else if (msg.type === "prompt") openPrompt(msg.prompt);
  else if (msg.type === "prompt_closed") closePrompt();
  else if (msg.type === "result") {
    const p = window.torc.prompt;
    if (p && p.episode_id === msg.result.episode_id) closePrompt();
    showResult(msg.result);
  }
  else if (msg.type === "episode_started") $("result").textContent = "";
}

async function connect() {
  const ws = new WebSocket(withToken((location.protocol === "https:" ? "wss://" : "ws://") +
    location.host + "/ws"));
  ws.onmessage = (ev) => handle(JSON.parse(ev.data));
  ws.onopen = async () => {
    $("link").textContent = "live"; $("link").className = "good";
    const st = await getJson("/api/state");
    $("cell").textContent = "cell " + st.ns;
    fillSelect($("scene-select"), st.scenes, true);
    $("history").tBodies[0].replaceChildren();
    st.steps.forEach(addHistory);
    if (st.steps.length) showStep(st.steps[st.steps.length - 1]);
    if (st.prompt) openPrompt(st.prompt);
    showResult(st.result);
    if (st.running) $("episode-msg").textContent = "episode " + st.running + " running";
  };
  ws.onclose = () => {
    $("link").textContent = "disconnected, retrying"; $("link").className = "bad";
    setTimeout(connect, 1000);
  };
}

connect();
refreshServices();
setInterval(refreshServices, 2000);
