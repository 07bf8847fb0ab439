// The subjects screen: upload footage, follow its analysis, read its coverage report.
"use strict";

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
  if (!FINAL.has(job.state) && box.dataset.subject === subject.id && updateProgress(box, job, "Analysis")) return;
  box.dataset.subject = subject.id;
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

