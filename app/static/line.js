// The line screen: one new line (a file or a recording), its progress, and the result: the
// original and the dubbed video in step, the timeline, the selection, the downloads.
"use strict";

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
  if (!FINAL.has(job.state) && box.dataset.job === job.id && updateProgress(box, job, "Progress")) return;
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

