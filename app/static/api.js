// The studio's link to the /v1 API: requests with the session's key, upload progress, media as
// blobs (a <video> cannot send an Authorization header), and API errors shown next to their field.
"use strict";

const KEY_STORAGE = "rewrite.apiKey";

class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

const Api = {
  key() { return sessionStorage.getItem(KEY_STORAGE); },
  setKey(key) { key ? sessionStorage.setItem(KEY_STORAGE, key) : sessionStorage.removeItem(KEY_STORAGE); },

  headers() {
    const key = Api.key();
    return key ? { Authorization: `Bearer ${key}` } : {};
  },

  // One request; resolves to the parsed JSON (null for 204), rejects with ApiError.
  // `body` is a FormData or nothing; `onUpload(fraction)` follows the upload.
  request(method, path, { body = null, onUpload = null, responseType = "json" } = {}) {
    return new Promise((resolve, reject) => {
      const xhr = new XMLHttpRequest();
      xhr.open(method, path);
      for (const [name, value] of Object.entries(Api.headers())) xhr.setRequestHeader(name, value);
      xhr.responseType = responseType === "blob" ? "blob" : "text";
      if (onUpload) {
        xhr.upload.onprogress = (event) => { if (event.lengthComputable) onUpload(event.loaded / event.total); };
      }
      xhr.onload = async () => {
        if (xhr.status >= 200 && xhr.status < 300) {
          if (responseType === "blob") return resolve(xhr.response);
          return resolve(xhr.status === 204 || !xhr.responseText ? null : JSON.parse(xhr.responseText));
        }
        const text = responseType === "blob" ? await xhr.response.text() : xhr.responseText;
        let error = { code: "http_error", message: `the service answered ${xhr.status}` };
        try { error = JSON.parse(text).error || error; } catch (_) { /* not JSON: keep the status */ }
        reject(new ApiError(xhr.status, error.code, error.message));
      };
      xhr.onerror = () => reject(new ApiError(0, "unreachable", "the service does not answer; check that rewrite serve is running"));
      xhr.send(body);
    });
  },

  get(path) { return Api.request("GET", path); },
  post(path, body, onUpload) { return Api.request("POST", path, { body, onUpload }); },
  del(path) { return Api.request("DELETE", path); },

  // An object URL of a protected media file, cached per path (results never change once made).
  _blobs: new Map(),
  async objectUrl(path) {
    if (!Api._blobs.has(path)) {
      Api._blobs.set(path, Api.request("GET", path, { responseType: "blob" }).then((blob) => URL.createObjectURL(blob)));
    }
    try {
      return await Api._blobs.get(path);
    } catch (error) {
      Api._blobs.delete(path);
      throw error;
    }
  },

  // Save a protected file under `filename`, as a link with `download` would.
  async download(path, filename) {
    const link = document.createElement("a");
    link.href = await Api.objectUrl(path);
    link.download = filename;
    document.body.append(link);
    link.click();
    link.remove();
  },
};

// --- errors next to their field ---------------------------------------------------------------

const FILE_CODES = new Set(["empty_media", "not_media", "corrupt_media", "no_video_stream", "no_audio_stream",
  "too_long", "file_too_large", "no_speech", "too_many_files", "request_too_large"]);

// The control of `form` an API error is about: a file input holding the file the message names (or
// the form's file input for a media error), else the control whose data-api-names the message cites.
function fieldFor(form, error) {
  const controls = [...form.querySelectorAll("[data-api-names]")];
  const message = error.message || "";
  for (const input of controls.filter((c) => c.type === "file")) {
    if ([...input.files].some((file) => message.includes(`'${file.name}'`))) return input;
  }
  if (FILE_CODES.has(error.code)) return controls.find((c) => c.type === "file" && c.files.length) || null;
  for (const control of controls) {
    const names = control.dataset.apiNames.split(" ");
    if (names.some((name) => new RegExp(`(^|[^a-z_])'?${name}'?([= ]|$)`).test(message))) return control;
  }
  return null;
}

function errorSlot(control, form) {
  if (control && control.classList.contains("field-error")) return control;
  if (control) return document.getElementById(`${control.id}-error`);
  return document.getElementById(`${form.id.replace(/-form$/, "")}-form-error`);
}

function clearErrors(form) {
  for (const slot of form.querySelectorAll(".field-error")) slot.textContent = "";
  for (const control of form.querySelectorAll("[aria-invalid]")) control.removeAttribute("aria-invalid");
}

// Show `error` (an ApiError) next to the field at fault in `form`, in the API's own words.
function showError(form, error) {
  const control = fieldFor(form, error);
  const slot = errorSlot(control, form);
  slot.textContent = error.message;
  slot.dataset.code = error.code;
  if (control && !control.classList.contains("field-error")) {
    control.setAttribute("aria-invalid", "true");
    control.setAttribute("aria-errormessage", slot.id);
    control.focus();
  }
}
