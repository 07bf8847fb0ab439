// The studio's shell: the key, screens, notices, shared form pieces, the batch screen and the job
// list. One poller keeps every view in step with the job store and tells when a job ends.
// subjects.js and line.js hold the other two screens.
"use strict";

const FINAL = new Set(["succeeded", "failed", "canceled"]);
const POLL_MS = 1000;
const state = { subjects: [], jobs: new Map(), lineJob: null, batchId: null, subjectId: null, subjectFinal: false };
const $ = (id) => document.getElementById(id);

// --- screens and the key ----------------------------------------------------------------------

function showScreen(name) {
  for (const screen of document.querySelectorAll(".screen")) screen.hidden = screen.id !== `${name}-screen`;
  for (const link of document.querySelectorAll("nav a[data-screen]")) {
    link.toggleAttribute("aria-current", link.dataset.screen === name);
    if (link.dataset.screen === name) link.setAttribute("aria-current", "page");
  }
}

function route() {
  const name = (location.hash || "#subjects").slice(1);
  showScreen(["subjects", "line", "batch", "jobs"].includes(name) ? name : "subjects");
}

async function start() {
  try {
    await Api.get("/v1/jobs?limit=1");
  } catch (error) {
    if (error.status === 401) return askKey(Api.key() ? error.message : "");
    throw error;
  }
  $("forget-key").hidden = !Api.key();
  route();
  lineOptions().catch(() => {});  // optional extras: the form works without them
  await refreshSubjects();
  poll();
}

function askKey(message) {
  showScreen("key");
  $("key-input-error").textContent = message;
  $("key-input").focus();
}

$("key-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  Api.setKey($("key-input").value.trim());
  $("key-input").value = "";
  try {
    await start();
  } catch (error) {
    $("key-input-error").textContent = error.message;
  }
});
$("forget-key").addEventListener("click", () => { Api.setKey(null); location.reload(); });
window.addEventListener("hashchange", () => { if (!$("key-screen").hidden && Api.key() === null) return; route(); });

// --- toasts -----------------------------------------------------------------------------------

function toast(text, kind = "info", action = null) {
  const item = el("div", { class: `toast ${kind}` }, el("span", { text }), action,
    el("button", { type: "button", class: "link", "aria-label": "Dismiss", text: "×", onclick: () => item.remove() }));
  $("toasts").append(item);
  while ($("toasts").children.length > 3) $("toasts").firstElementChild.remove();  // the newest three
  setTimeout(() => item.remove(), 12000);
}

// --- shared form pieces -----------------------------------------------------------------------

// Drag and drop onto a .drop zone fills its file input.
for (const zone of document.querySelectorAll(".drop")) {
  const input = $(zone.dataset.for);
  zone.addEventListener("dragover", (event) => { event.preventDefault(); zone.classList.add("over"); });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (event) => {
    event.preventDefault();
    zone.classList.remove("over");
    const transfer = new DataTransfer();
    for (const file of [...event.dataTransfer.files].slice(0, input.multiple ? undefined : 1)) transfer.items.add(file);
    input.files = transfer.files;
    input.dispatchEvent(new Event("change", { bubbles: true }));
  });
}

// One optional transcript box per chosen file.
function perFileTranscripts(input, container, prefix) {
  input.addEventListener("change", () => {
    container.replaceChildren(...[...input.files].map((file, i) => el("div", { class: "file-row" },
      el("label", { for: `${prefix}-${i}`, text: `Transcript of ${file.name} (optional)` }),
      el("textarea", { id: `${prefix}-${i}`, rows: "2", "data-transcript": "" }))));
  });
}
perFileTranscripts($("subject-videos"), $("subject-transcripts"), "subject-transcript");
perFileTranscripts($("batch-audio"), $("batch-transcripts"), "batch-transcript");

for (const id of ["line-alpha", "batch-alpha"]) {
  const show = () => { $(`${id}-value`).textContent = Number($(id).value).toFixed(2); };
  $(id).addEventListener("input", show);
  show();
}

async function submit(form, path, fill, uploadBar) {
  clearErrors(form);
  const body = new FormData();
  fill(body);
  const button = form.querySelector("button[type=submit]");
  button.disabled = true;
  uploadBar.hidden = false;
  uploadBar.value = 0;
  try {
    return await Api.post(path, body, (fraction) => { uploadBar.value = fraction; });
  } catch (error) {
    showError(form, error);
    return null;
  } finally {
    button.disabled = false;
    uploadBar.hidden = true;
  }
}

const transcriptsOf = (container) => [...container.querySelectorAll("[data-transcript]")].map((box) => box.value.trim());
const shortId = (id) => id.slice(0, 12);
const pct = (value) => `${Math.round((value || 0) * 100)} %`;

// A job's state, stage, progress, the seconds of the stages done, and a Cancel button.
function progressBlock(job, what) {
  const stages = Object.entries(job.timings.stages || {});
  return el("div", { class: "progress-block", "data-job": job.id },
    el("label", { for: `progress-${job.id}`, text: `${what}: ${job.state}${job.stage ? ` · ${job.stage.replace(/_/g, " ")}` : ""} · ${pct(job.progress)}` }),
    el("progress", { id: `progress-${job.id}`, max: "1", value: String(job.progress || 0) }),
    stages.length ? el("p", { class: "hint stages", text: stages.map(([s, t]) => `${s} ${t.toFixed(1)} s`).join(" · ") } ) : null,
    el("button", { type: "button", text: "Cancel", onclick: () => cancelJob(job.id) }));
}

// Bring the progress block of `job` in `box` up to date in place, so a keyboard user's focus (on
// Cancel) stays; false if `box` shows no block of this job.
function updateProgress(box, job, what) {
  const block = box.querySelector(`.progress-block[data-job="${job.id}"]`);
  if (!block) return false;
  const fresh = progressBlock(job, what);
  block.querySelector("label").textContent = fresh.querySelector("label").textContent;
  block.querySelector("progress").value = job.progress || 0;
  block.querySelector(".stages")?.remove();
  const stages = fresh.querySelector(".stages");
  if (stages) block.querySelector("progress").after(stages);
  const badge = box.querySelector("h3 .state");
  if (badge) { badge.textContent = job.state; badge.className = `state ${job.state}`; }
  return true;
}

// --- batch ------------------------------------------------------------------------------------

$("batch-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const form = event.target;
  const audios = [...$("batch-audio").files];
  if (!audios.length) return showError(form, { code: "bad_option", message: "choose one or more 'audio' files" });
  const batch = await submit(form, "/v1/batches", (body) => {
    body.append("subject_id", $("batch-subject").value);
    body.append("alpha", $("batch-alpha").value);
    const transcripts = transcriptsOf($("batch-transcripts"));
    audios.forEach((file, i) => { body.append("audio", file); body.append("transcript", transcripts[i] || ""); });
  }, $("batch-upload"));
  if (!batch) return;
  state.batchId = batch.id;
  for (const job of batch.jobs) state.jobs.set(job.id, job);
  $("batch-result").hidden = false;
  $("batch-heading").textContent = `Batch ${shortId(batch.id)}: ${batch.jobs.length} lines`;
  renderBatch();
});

function renderBatch() {
  if (!state.batchId) return;
  const jobs = [...state.jobs.values()].filter((j) => j.batch_id === state.batchId).reverse();
  syncRows($("batch-rows"), jobs, (job) => el("tr", { "data-job": job.id },
    el("td", { text: job.inputs.audio ? job.inputs.audio.filename : shortId(job.id) }),
    el("td", {}, el("span", { class: `state ${job.state}`, text: job.state })),
    el("td", {}, el("progress", { max: "1", value: String(job.progress || 0), "aria-label": `Progress of ${shortId(job.id)}` })),
    el("td", {}, job.state === "succeeded" ? resultLinks(job) : el("span", { text: job.error ? job.error.message : job.stage || "" }))));
}

// Put one row per job in `tbody`, rebuilding only the rows whose job changed, so the focus of a
// keyboard user stays where it is while the list updates.
function syncRows(tbody, jobs, build) {
  const current = new Map([...tbody.children].map((row) => [row.dataset.job, row]));
  const rows = jobs.map((job) => {
    const signature = JSON.stringify([job.state, job.progress, job.stage, job.error && job.error.code]);
    const old = current.get(job.id);
    if (old && old.dataset.signature === signature) return old;
    const row = build(job);
    row.dataset.signature = signature;
    if (old) old.replaceWith(row);
    return row;
  });
  const same = rows.length === tbody.children.length && rows.every((row, i) => tbody.children[i] === row);
  if (!same) tbody.replaceChildren(...rows);
}

function resultLinks(job) {
  return el("span", {},
    el("button", { type: "button", class: "link", text: "Open", onclick: () => { location.hash = "#line"; state.lineJob = job.id; renderLineJob(job); } }),
    " · ",
    el("a", { href: job.result_url, onclick: (event) => { event.preventDefault(); Api.download(job.result_url, `${job.id}.mp4`).catch((e) => toast(e.message, "error")); }, text: "mp4" }));
}

// --- job list and the poller ------------------------------------------------------------------

async function cancelJob(id) {
  try {
    const job = await Api.post(`/v1/jobs/${id}/cancel`, null);
    toast(job.state === "canceled" ? `Job ${shortId(id)} canceled` : `Job ${shortId(id)} stops at its next stage`);
  } catch (error) { toast(error.message, "error"); }
}

async function deleteJob(job) {
  try {
    await (job.kind === "subject" ? Api.del(`/v1/subjects/${job.subject_id}`) : Api.del(`/v1/jobs/${job.id}`));
    state.jobs.delete(job.id);
    renderJobs();
    if (job.kind === "subject") refreshSubjects();
  } catch (error) {
    $("jobs-error").textContent = error.message;
  }
}

function renderJobs() {
  const jobs = [...state.jobs.values()];
  const active = jobs.filter((j) => !FINAL.has(j.state)).length;
  $("active-count").hidden = !active;
  $("active-count").textContent = String(active);
  syncRows($("job-rows"), jobs, (job) => el("tr", { "data-job": job.id },
    el("td", {}, job.kind === "dub" && job.state === "succeeded"
      ? el("button", { type: "button", class: "link", text: shortId(job.id), onclick: () => { location.hash = "#line"; state.lineJob = job.id; renderLineJob(job); } })
      : el("code", { text: shortId(job.id) })),
    el("td", { text: job.kind }),
    el("td", {}, el("span", { class: `state ${job.state}`, text: job.state }), job.error ? el("small", { class: "error", text: ` ${job.error.message}` }) : null),
    el("td", {}, el("progress", { max: "1", value: String(job.progress || 0), "aria-label": `Progress of ${shortId(job.id)}` }), el("small", { text: ` ${job.stage ? job.stage.replace(/_/g, " ") : ""}` })),
    el("td", { text: new Date(job.timings.created_at).toLocaleTimeString() }),
    el("td", {}, FINAL.has(job.state)
      ? el("button", { type: "button", class: "danger", text: "Delete", "aria-label": `Delete job ${shortId(job.id)}`, onclick: () => deleteJob(job) })
      : el("button", { type: "button", text: "Cancel", "aria-label": `Cancel job ${shortId(job.id)}`, onclick: () => cancelJob(job.id) }))));
}

function notifyEnded(job) {
  const what = job.kind === "subject" ? "Subject analysis" : `Line ${job.inputs.audio ? job.inputs.audio.filename : shortId(job.id)}`;
  const open = job.kind === "dub" && job.state === "succeeded"
    ? el("button", { type: "button", class: "link", text: "Open", onclick: () => { location.hash = "#line"; state.lineJob = job.id; renderLineJob(job); } }) : null;
  toast(`${what} ${job.state}${job.error ? `: ${job.error.message}` : ""}`, job.state === "succeeded" ? "ok" : "error", open);
}

async function poll() {
  try {
    const page = await Api.get("/v1/jobs?limit=100");
    const fresh = new Map(page.items.map((job) => [job.id, job]));
    for (const job of fresh.values()) {
      const before = state.jobs.get(job.id);
      if (before && !FINAL.has(before.state) && FINAL.has(job.state)) {
        notifyEnded(job);
        if (job.kind === "subject") refreshSubjects();
      }
    }
    state.jobs = fresh;
    renderJobs();
    renderBatch();
    if (state.lineJob && fresh.has(state.lineJob)) renderLineJob(fresh.get(state.lineJob));
    if (state.subjectId && !state.subjectFinal) await openSubject(state.subjectId);
  } catch (error) {
    if (error.status === 401) return askKey(error.message);
  }
  setTimeout(poll, POLL_MS);
}

// After every deferred script (subjects.js, line.js) has run.
document.addEventListener("DOMContentLoaded", () => start().catch((error) => toast(error.message, "error")));
