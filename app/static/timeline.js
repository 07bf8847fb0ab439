// The timeline under a dubbed video: words, phones, viseme classes and the footage video each
// phone's mouth came from, on one time axis with a playhead; a phone is a button that seeks the
// video there and shows where its mouth came from and what it cost.
"use strict";

const PIXELS_PER_SECOND = 420;  // room for the label of a 50 ms phone

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [name, value] of Object.entries(attrs)) {
    if (name === "class") node.className = value;
    else if (name === "text") node.textContent = value;
    else if (name.startsWith("on")) node.addEventListener(name.slice(2), value);
    else if (value !== null && value !== undefined && value !== false) node.setAttribute(name, value === true ? "" : value);
  }
  node.append(...children.filter((child) => child !== null && child !== undefined));
  return node;
}

function visemeColour(number, kind) {
  if (kind === "silence") return "hsl(220 8% 82%)";
  return `hsl(${(number * 47) % 360} ${kind === "vowel" ? 62 : 48}% ${kind === "vowel" ? 74 : 64}%)`;
}

function sourceColour(index) {
  return `hsl(${(index * 97 + 20) % 360} 55% 60%)`;
}

const fmt = (value, digits = 2) => (value === null || value === undefined ? "–" : Number(value).toFixed(digits));

// Build the timeline of `data` (GET /v1/jobs/{id}/timeline) controlling `video`; `onSource(phone)`
// is called to play the footage a phone came from.
function buildTimeline(data, video, onSource) {
  const width = Math.round(data.duration * PIXELS_PER_SECOND);
  const place = (start, end) => `left:${(start / data.duration) * 100}%;width:${((end - start) / data.duration) * 100}%`;
  const videos = [...new Set(data.phones.filter((p) => p.source).map((p) => p.source.video))];
  const detail = el("div", { class: "phone-detail", "aria-live": "polite", id: "phone-detail" },
    el("p", { class: "hint", text: "Select a phone to see which footage clip its mouth came from." }));

  const track = (name, items) => el("div", { class: "track", role: "group", "aria-label": name },
    el("span", { class: "track-name", "aria-hidden": "true", text: name }), ...items);
  const words = data.words.map((w) => el("span", { class: "seg word", style: place(w.start, w.end), title: w.word, text: w.word }));
  const phones = data.phones.map((p, index) => el("button", {
    type: "button", class: "seg phone", style: `${place(p.start, p.end)};background:${visemeColour(p.viseme, p.viseme_kind)}`,
    "aria-label": `${p.phone} at ${fmt(p.start)} s`, "data-index": index, text: p.phone,
    onclick: () => select(index),
  }));
  const visemes = data.phones.map((p) => el("span", {
    class: "seg viseme", style: `${place(p.start, p.end)};background:${visemeColour(p.viseme, p.viseme_kind)}`,
    title: `viseme ${p.viseme} ${p.viseme_name}`, text: String(p.viseme),
  }));
  const sources = data.phones.map((p) => el("span", {
    class: `seg source${p.source && p.source.fallback ? " fallback" : ""}`,
    style: `${place(p.start, p.end)};background:${p.source ? sourceColour(videos.indexOf(p.source.video)) : "#eee"}`,
    title: p.source ? `${p.source.video} frames ${p.source.frames[0]}–${p.source.frames.at(-1)}` : "",
    text: p.source ? p.source.video.replace(/^video-/, "v") : "",
  }));
  const playhead = el("div", { class: "playhead", "aria-hidden": "true" });
  const lanes = el("div", { class: "lanes", style: `width:max(100%, ${width}px)` },
    track("Words", words), track("Phones", phones), track("Visemes", visemes), track("Footage", sources), playhead);
  const scroller = el("div", { class: "timeline-scroll", tabindex: "0", "aria-label": "Timeline (scroll sideways)" }, lanes);

  function select(index) {
    const p = data.phones[index];
    for (const button of phones) button.classList.toggle("selected", Number(button.dataset.index) === index);
    video.currentTime = p.start + 0.001;
    const s = p.source;
    detail.replaceChildren(
      el("h4", { text: `/${p.phone}/ ${fmt(p.start)}–${fmt(p.end)} s · viseme ${p.viseme} ${p.viseme_name}` }),
      s ? el("dl", { class: "facts" },
        el("dt", { text: "Mouth from" }), el("dd", { text: `${s.video}, frames ${s.frames[0]}–${s.frames.at(-1)} (clip ${s.clip}, ${s.clip_triphone})` }),
        el("dt", { text: "Target triphone" }), el("dd", { text: s.triphone + (s.fallback ? (s.available ? " (lip-shape trade-off)" : " (not in the footage: fallback)") : "") }),
        el("dt", { text: "Costs" }), el("dd", { text: `D_p ${fmt(s.d_p, 3)} · D_s ${fmt(s.d_s, 3)} · D_t ${fmt(s.d_t, 3)} · D_c ${fmt(s.d_c, 3)}` }),
      ) : el("p", { text: "No clip recorded for this phone." }),
      s ? el("button", { type: "button", text: "Play this footage clip", onclick: () => onSource(p) }) : null,
    );
  }

  video.addEventListener("timeupdate", () => {
    playhead.style.left = `${(video.currentTime / data.duration) * 100}%`;
    const x = playhead.offsetLeft;  // keep the playhead in view while the video plays
    if (x < scroller.scrollLeft || x > scroller.scrollLeft + scroller.clientWidth - 80) scroller.scrollLeft = Math.max(0, x - 80);
  });
  const legend = el("p", { class: "legend" }, "Footage videos: ",
    ...videos.map((v, i) => el("span", { class: "swatch", style: `background:${sourceColour(i)}`, text: v })),
    data.phones.some((p) => p.source && p.source.fallback) ? el("span", { class: "swatch fallback", text: "fallback" }) : null);
  return el("div", { class: "timeline" }, scroller, legend, detail);
}
