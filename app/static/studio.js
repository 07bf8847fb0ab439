// The studio's screens: subjects, one line, a batch, the job list. One poller keeps every view in
// step with the job store and tells when a job ends.
"use strict";

const FINAL = new Set(["succeeded", "failed", "canceled"]);
const POLL_MS = 1000;
const state = { subjects: [], jobs: new Map(), lineJob: null, batchId: null, subjectId: null, shown: new Set() };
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

// --- subjects ---------------------------------------------------------------------------------

$("subject-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const form = event.target;
  const videos = [...$("subject-videos").files];
  if (!videos.length) return showError(form, { code: "bad_option", message: "choose at least one 'video' file of the person talking" });
  const subject = await submit(form, "/v1/subjects", (body) => {
    if ($("subject-name").value.trim()) body.append("name", $("subject-name").value.trim());
    const transcripts = transcriptsOf($("subject-transcripts"));
    videos.forEach((file, i) => { body.append("video", file); body.append("transcript", transcripts[i] || ""); });
  }, $("subject-upload"));
  if (!subject) return;
  toast(`Subject ${subject.name} uploaded; analysing`);
  form.reset();
  $("subject-transcripts").replaceChildren();
  await refreshSubjects();
  openSubject(subject.id);
});

async function refreshSubjects() {
  const page = await Api.get("/v1/subjects?limit=100");
  state.subjects = page.items;
  if (!page.items.length) $("subject-list").replaceChildren(el("li", { class: "hint", text: "None yet: upload footage of the person on the left." }));
  else $("subject-list").replaceChildren(...page.items.map((s) => el("li", {},
    el("button", { type: "button", class: "link", onclick: () => openSubject(s.id), text: s.name }),
    el("span", { class: `state ${s.state}`, text: s.state }))));
  for (const id of ["line-subject", "batch-subject"]) {
    const select = $(id);
    const chosen = select.value;
    const usable = page.items.filter((s) => !["failed", "canceled"].includes(s.state));
    select.replaceChildren(...usable.map((s) => el("option", { value: s.id, text: `${s.name} (${s.state})` })));
    if (!usable.length) select.append(el("option", { value: "", text: "no subject yet: create one first" }));
    if (usable.some((s) => s.id === chosen)) select.value = chosen;
  }
}

async function openSubject(id) {
  state.subjectId = id;
  const subject = await Api.get(`/v1/subjects/${id}`);
  state.subjectFinal = FINAL.has(subject.job.state);
  renderSubject(subject);
}

function renderSubject(subject) {
  const box = $("subject-detail");
  box.hidden = false;
  const job = subject.job;
  const parts = [el("h3", { text: `${subject.name}` }, el("span", { class: `state ${subject.state}`, text: subject.state })),
    el("p", { class: "hint", text: `${subject.videos.length} video(s), ${subject.videos.reduce((t, v) => t + v.duration, 0).toFixed(1)} s · id ${subject.id}` })];
  if (!FINAL.has(job.state)) {
    parts.push(progressBlock(job, "Analysis"));
  } else if (job.error) {
    parts.push(el("p", { class: "error", role: "alert", text: `${job.error.code}: ${job.error.message}` }));
  }
  if (subject.coverage) parts.push(coverageBlock(subject.coverage));
  parts.push(el("button", { type: "button", class: "danger", text: "Delete subject", onclick: async () => {
    try {
      await Api.del(`/v1/subjects/${subject.id}`);
      box.hidden = true;
      toast(`Subject ${subject.name} deleted`);
      refreshSubjects();
    } catch (error) { toast(error.message, "error"); }
  } }));
  box.replaceChildren(...parts);
}

function coverageBlock(report) {
  const visemes = Object.entries(report.visemes || {});
  const most = Math.max(1, ...visemes.map(([, count]) => count));
  const phonemes = Object.keys(report.phonemes || {});
  const missingPhonemes = report.missing_phonemes || [];
  const missingVisemes = report.missing_visemes || [];
  const unusable = report.unusable_frames || { total: 0, by_reason: {} };
  const chips = (items) => (items.length ? el("ul", { class: "chips" }, ...items.map((t) => el("li", { text: t }))) : el("p", { text: "none" }));
  return el("div", { class: "coverage" },
    el("h4", { text: "Coverage" }),
    el("dl", { class: "facts" },
      el("dt", { text: "Footage" }), el("dd", { text: `${report.videos} video(s), ${report.duration_s} s, ${report.frames} frames` }),
      el("dt", { text: "Clips" }), el("dd", { text: `${report.usable_clips} usable of ${report.clips}` }),
      el("dt", { text: "Unusable frames" }), el("dd", { text: unusable.total ? `${unusable.total}: ${Object.entries(unusable.by_reason).map(([r, n]) => `${r} ${n}`).join(", ")}` : "none" }),
      el("dt", { text: "Viseme classes" }), el("dd", { text: `${visemes.length - missingVisemes.length} of ${visemes.length} covered` }),
      el("dt", { text: "Phonemes" }), el("dd", { text: `${phonemes.length - missingPhonemes.length} of ${phonemes.length} covered` }),
      el("dt", { text: "Triphones" }), el("dd", { text: `${report.distinct_triphones} distinct; ${Math.round(report.common_triphone_coverage * 1000) / 10} % of common English triphones` })),
    el("div", { class: "viseme-bars", role: "img", "aria-label": `Clips per viseme class; ${missingVisemes.length} classes have none` },
      ...visemes.map(([name, count]) => el("div", { class: count ? "bar" : "bar gap", title: `${name}: ${count} clip(s)` },
        el("span", { style: `height:${(100 * count) / most}%` }), el("small", { text: name.replace(/[/]/g, "") })))),
    el("h4", { text: "Gaps" }),
    el("p", { class: "hint", text: "Viseme classes with no clip (those mouths fall back on the nearest class):" }), chips(missingVisemes),
    el("p", { class: "hint", text: "Missing phonemes:" }), chips(missingPhonemes),
    el("p", { class: "hint", text: "Common English triphones missing (first 25):" }), chips((report.common_triphones_missing || []).slice(0, 25)),
    el("h4", { text: "Record these sentences next" }),
    el("ol", { class: "suggestions" }, ...(report.suggested_sentences || []).map((s) => el("li", {}, el("q", { text: s.text }),
      el("small", { class: "hint", text: ` adds ${s.new_phonemes.length} phoneme(s), ${s.new_triphones.length} triphone(s)` })))),
    ...(report.warnings || []).map((w) => el("p", { class: "warning", text: w })));
}

function progressBlock(job, what) {
  const stages = Object.entries(job.timings.stages || {});
  return el("div", { class: "progress-block" },
    el("label", { for: `progress-${job.id}`, text: `${what}: ${job.state}${job.stage ? ` · ${job.stage.replace(/_/g, " ")}` : ""} · ${pct(job.progress)}` }),
    el("progress", { id: `progress-${job.id}`, max: "1", value: String(job.progress || 0), "data-job": job.id }),
    stages.length ? el("p", { class: "hint stages", text: stages.map(([s, t]) => `${s} ${t.toFixed(1)} s`).join(" · ") } ) : null,
    el("button", { type: "button", text: "Cancel", onclick: () => cancelJob(job.id) }));
}

// --- one line ---------------------------------------------------------------------------------

// Options of POST /v1/jobs that this service has beyond the form's own (a background video, insert
// times, ...), read from its OpenAPI schema, so the form offers exactly what the API accepts.
const EXTRA_OPTIONS = ["background", "at", "until", "person"];

async function lineOptions() {
  const schema = await (await fetch("/openapi.json")).json();
  const body = schema.paths["/v1/jobs"].post.requestBody.content["multipart/form-data"].schema.properties;
  const box = $("insert-options");
  for (const name of EXTRA_OPTIONS.filter((n) => body[n]) ) {
    const spec = body[name];
    const id = `line-${name}`;
    const input = spec.format === "binary"
      ? el("input", { id, name, type: "file", accept: "video/*", "data-api-names": name })
      : el("input", { id, name, type: spec.type === "number" ? "number" : "text", step: "any", "data-api-names": name });
    box.append(el("label", { for: id, text: `${name[0].toUpperCase()}${name.slice(1)} (optional)` }),
      el("p", { class: "hint", text: spec.description || "" }), input,
      el("p", { class: "field-error", id: `${id}-error`, role: "alert" }));
  }
  box.hidden = !box.children.length;
}

let recorder = null;
let recorded = null;
$("record-button").addEventListener("click", async () => {
  if (recorder) { recorder.stop(); return; }
  try {
    const stream = await navigator.mediaDevices.getUserMedia({ audio: true });
    const chunks = [];
    recorder = new MediaRecorder(stream);
    recorder.ondataavailable = (event) => chunks.push(event.data);
    recorder.onstop = () => {
      stream.getTracks().forEach((t) => t.stop());
      const type = recorder.mimeType || "audio/webm";
      recorded = new File(chunks, `recording.${type.includes("ogg") ? "ogg" : "webm"}`, { type });
      $("record-preview").src = URL.createObjectURL(recorded);
      $("record-preview").hidden = false;
      $("record-state").textContent = `recorded ${(recorded.size / 1024).toFixed(0)} kB; it is used unless you choose a file`;
      $("record-button").textContent = "Record again";
      $("record-button").setAttribute("aria-pressed", "false");
      recorder = null;
    };
    recorder.start();
    $("record-button").textContent = "Stop";
    $("record-button").setAttribute("aria-pressed", "true");
    $("record-state").textContent = "recording…";
  } catch (error) {
    $("line-audio-error").textContent = `cannot record here (${error.message}); choose an audio file instead`;
  }
});

$("line-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const form = event.target;
  const audio = $("line-audio").files[0] || recorded;
  if (!audio) return showError(form, { code: "bad_option", message: "choose the 'audio' file of the new line, or record it" });
  const job = await submit(form, "/v1/jobs", (body) => {
    body.append("subject_id", $("line-subject").value);
    body.append("audio", audio);
    if ($("line-transcript").value.trim()) body.append("transcript", $("line-transcript").value.trim());
    body.append("alpha", $("line-alpha").value);
    if ($("line-compare").checked) body.append("debug", "side_by_side");
    for (const input of $("insert-options").querySelectorAll("input")) {
      if (input.type === "file" && input.files.length) body.append(input.name, input.files[0]);
      else if (input.type !== "file" && input.value.trim()) body.append(input.name, input.value.trim());
    }
  }, $("line-upload"));
  if (!job) return;
  state.lineJob = job.id;
  state.jobs.set(job.id, job);
  renderLineJob(job);
  watchLine(job);
});

// Follow the line's job by long polling: every stage and progress step shows as soon as it happens.
async function watchLine(job) {
  while (!FINAL.has(job.state) && state.lineJob === job.id) {
    try {
      job = await Api.get(`/v1/jobs/${job.id}?wait=20`);
    } catch (error) {
      return toast(error.message, "error");
    }
    if (state.lineJob === job.id) renderLineJob(job);
  }
}

function renderLineJob(job) {
  const box = $("line-job");
  box.hidden = false;
  if (box.dataset.job === job.id && box.dataset.state === job.state && job.state === "succeeded") return;
  box.dataset.job = job.id;
  box.dataset.state = job.state;
  const head = el("h3", { text: `Line ${shortId(job.id)} ` }, el("span", { class: `state ${job.state}`, text: job.state }));
  if (!FINAL.has(job.state)) return box.replaceChildren(head, progressBlock(job, "Progress"));
  if (job.state !== "succeeded") {
    return box.replaceChildren(head, el("p", { class: "error", role: "alert", text: job.error ? `${job.error.code}: ${job.error.message}` : "canceled" }));
  }
  box.replaceChildren(head, el("p", { text: "Loading the result…" }));
  renderResult(box, head, job).catch((error) => box.append(el("p", { class: "error", text: error.message })));
}

async function renderResult(box, head, job) {
  const [timeline, subject] = await Promise.all([Api.get(`/v1/jobs/${job.id}/timeline`), Api.get(`/v1/subjects/${job.subject_id}`)]);
  const dubbed = el("video", { controls: true, playsinline: true, preload: "auto", id: "dubbed-video", "aria-label": "Dubbed video" });
  dubbed.src = await Api.objectUrl(job.result_url);
  const original = el("video", { muted: true, playsinline: true, preload: "auto", id: "original-video", "aria-label": "Original footage (muted, follows the dubbed video)" });
  const source = el("video", { controls: true, playsinline: true, preload: "auto", id: "source-video", "aria-label": "Footage clip a phone came from" });
  let originalPane;
  if (job.artifacts["side_by_side.mp4"]) {
    original.src = await Api.objectUrl(job.artifacts["side_by_side.mp4"]);
    syncPlayers(dubbed, original);
    originalPane = el("figure", { class: "pane" }, el("div", { class: "crop-left" }, original), el("figcaption", { text: "Original: the background footage, unchanged" }));
  } else {
    originalPane = el("figure", { class: "pane" }, el("p", { class: "hint", text: "Rendered without the side-by-side comparison (tick “Render the original side by side”)." }));
  }
  const playSource = async (phone) => {
    const s = phone.source;
    const index = Number(s.video.replace(/^video-/, ""));
    const fps = (subject.videos[index] && subject.videos[index].fps) || 25;
    source.src = await Api.objectUrl(`/v1/subjects/${job.subject_id}/footage/${s.video}`);
    sourcePane.hidden = false;
    const from = s.frames[0] / fps;
    const until = (s.frames.at(-1) + 1) / fps;
    source.currentTime = from;
    const stop = () => { if (source.currentTime >= until) { source.pause(); source.removeEventListener("timeupdate", stop); } };
    source.addEventListener("timeupdate", stop);
    source.play().catch(() => {});
    sourceCaption.textContent = `Footage ${s.video}, frames ${s.frames[0]}–${s.frames.at(-1)}: the mouth of /${phone.phone}/`;
  };
  const sourceCaption = el("figcaption", { text: "" });
  const sourcePane = el("figure", { class: "pane small", hidden: true }, source, sourceCaption);
  const summary = timeline.selection;
  const downloads = [["result.mp4", job.result_url], ...Object.entries(job.artifacts).map(([name, url]) => [name, url])];
  box.replaceChildren(head,
    el("div", { class: "compare" }, originalPane, el("figure", { class: "pane" }, dubbed, el("figcaption", { text: "Dubbed" }))),
    buildTimeline(timeline, dubbed, playSource),
    sourcePane,
    el("div", { class: "grid2" },
      el("div", {},
        el("h4", { text: "Selection" }),
        el("dl", { class: "facts" },
          el("dt", { text: "Weights" }), el("dd", { text: `α ${summary.alpha} · β ${summary.beta} · γ ${summary.gamma}` }),
          el("dt", { text: "Total cost" }), el("dd", { text: fmt(summary.cost, 3) }),
          el("dt", { text: "Mean costs" }), el("dd", { text: `D_p ${fmt(summary.mean_d_p, 3)} · D_s ${fmt(summary.mean_d_s, 3)} · D_t ${fmt(summary.mean_d_t, 3)} · D_c ${fmt(summary.mean_d_c, 3)}` }),
          el("dt", { text: "Fallbacks" }), el("dd", { text: `${summary.fallbacks} of ${summary.triphones} (${summary.forced_fallbacks} not in the footage)` })),
        el("h4", { text: "Warnings" }),
        el("ul", { class: "warnings" }, ...(timeline.warnings.length || summary.guessed_words.length
          ? [...timeline.warnings.map((w) => el("li", { text: w })),
             ...(summary.guessed_words.length ? [el("li", { text: `pronunciation guessed for: ${summary.guessed_words.join(", ")}` })] : [])]
          : [el("li", { text: "none" })]))),
      el("div", {},
        el("h4", { text: "Downloads" }),
        el("ul", { class: "downloads" }, ...downloads.map(([name, url]) => el("li", {},
          el("a", { href: url, "data-download": name, onclick: (event) => {
            event.preventDefault();
            Api.download(url, name === "result.mp4" ? `${job.id}.mp4` : name).catch((error) => toast(error.message, "error"));
          }, text: name })))))));
}

// The original follows the dubbed player: play, pause, seek and rate, with drift corrected.
function syncPlayers(leader, follower) {
  const align = () => { if (Math.abs(follower.currentTime - leader.currentTime) > 0.08) follower.currentTime = leader.currentTime; };
  leader.addEventListener("play", () => { align(); follower.play().catch(() => {}); });
  leader.addEventListener("pause", () => { follower.pause(); align(); });
  leader.addEventListener("seeked", align);
  leader.addEventListener("timeupdate", align);
  leader.addEventListener("ratechange", () => { follower.playbackRate = leader.playbackRate; });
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

start().catch((error) => toast(error.message, "error"));
