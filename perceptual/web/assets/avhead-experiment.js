/* The avhead forced-choice experiment in the browser (jsPsych 8), built by `avhead experiment web`.
 *
 * The screens are those of the Qt app (perceptual/gui): participant fields, instructions,
 * practice with feedback, trials (fixation, the clip with its sound, the response grid by click
 * or key), breaks, progress and the end screen; before the trials the online screening
 * (calibration-noise level, headphone check, sound check).
 *
 * Two modes, chosen at start:
 *  - served by `avhead experiment serve`: the server plans the trial list (perceptual.trials)
 *    and stores every answer; the page moves on only after the server acknowledged the commit;
 *    a reload resumes at the first unanswered trial (the server says which);
 *  - any static host (JATOS, Pavlovia, a local file server): the page plans the list itself with
 *    the same seed rule (plan.js), keeps the answers in localStorage (a reload resumes) and in
 *    jsPsych's data, which the host saves (jatos.submitResultData, or a JSON download);
 *    `avhead experiment import` reads that file into the store.
 */
(function () {
  "use strict";
  const SITE = window.AVHEAD_SITE;
  const P = SITE.protocol;
  const PT = jsPsychModule.ParameterType;
  const params = new URLSearchParams(window.location.search);
  const S = {
    server: false, participant: null, info: {}, session: null, trials: [], answered: new Set(),
    status: null, resumed: false, screenedOut: false, rows: [], environment: {},
    practiceDoneShown: false, firstOfSitting: true, timingMethod: null,
  };

  const el = (html) => { const d = document.createElement("div"); d.innerHTML = html; return d.firstElementChild; };
  const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
  const nowUtc = () => new Date().toISOString();
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  const storageKey = () => `avhead:${P.sha256.slice(0, 16)}:${S.participant}`;
  const PARTICIPANT_RE = /^[A-Za-z0-9][A-Za-z0-9._-]{0,31}$/;
  const ALPHABET = "0123456789ABCDEFGHJKMNPQRSTVWXYZ";

  function newParticipantId() {
    const a = new Uint32Array(6); crypto.getRandomValues(a);
    return "P-" + Array.from(a, (x) => ALPHABET[x % 32]).join("");
  }

  // -- talking to the server -------------------------------------------------------------------

  class HttpError extends Error {
    constructor(status, message) { super(message); this.status = status; }
  }

  async function api(path, body) {
    const res = await fetch(path, {
      method: body === undefined ? "GET" : "POST",
      headers: { "Content-Type": "application/json" },
      body: body === undefined ? undefined : JSON.stringify(body),
      cache: "no-store",
    });
    let data = {};
    try { data = await res.json(); } catch (e) { data = {}; }
    if (!res.ok) throw new HttpError(res.status, data.error || `HTTP ${res.status}`);
    return data;
  }

  // Retries network failures until the server answers (the page never moves on unacknowledged);
  // an HTTP error (a refused post) is final.
  async function apiUntilAcknowledged(path, body, onWait) {
    for (let attempt = 0; ; attempt++) {
      try { return await api(path, body); } catch (e) {
        if (e instanceof HttpError) throw e;
        if (onWait) onWait(attempt);
        await sleep(Math.min(4000, 500 * (attempt + 1)));
      }
    }
  }

  async function detectServer() {
    if (params.get("mode") === "standalone") return false;
    try {
      const r = await fetch("api/ping", { cache: "no-store" });
      if (!r.ok) return false;
      const d = await r.json();
      return d.server === "avhead";
    } catch (e) { return false; }
  }

  // -- local persistence (static hosts) ----------------------------------------------------------

  function saveLocal() {
    if (S.server) return;
    try {
      localStorage.setItem(storageKey(), JSON.stringify({
        info: S.info, rows: S.rows, screenedOut: S.screenedOut, environment: S.environment,
      }));
    } catch (e) { /* private mode: no resume after a reload, the data still goes to the host */ }
  }

  function loadLocal() {
    try { return JSON.parse(localStorage.getItem(storageKey()) || "null"); } catch (e) { return null; }
  }

  function addRow(jsPsych, row) {
    S.rows.push(row);
    jsPsych.data.get().push(Object.assign({ trial_type: row.trial_type }, row));
    saveLocal();
  }

  function nextIndex() {
    for (let i = 0; i < S.trials.length; i++) if (!S.answered.has(i)) return i;
    return null;
  }

  function progress(role) {
    const planned = S.trials.filter((t) => t.role === role);
    return [planned.filter((t) => S.answered.has(t.index)).length, planned.length];
  }

  function sessionRow() {
    return {
      trial_type: "avhead-session", participant: S.participant, mode: "online",
      participant_info_json: JSON.stringify(S.info), protocol_name: P.name,
      protocol_sha256: P.sha256, stimuli_sha256: SITE.stimuli_sha256,
      site_avhead_version: SITE.avhead_version, created_utc: nowUtc(),
      environment_json: JSON.stringify(S.environment),
    };
  }

  function environment() {
    return {
      user_agent: navigator.userAgent, screen: `${screen.width}x${screen.height}`,
      window: `${window.innerWidth}x${window.innerHeight}`,
      device_pixel_ratio: window.devicePixelRatio,
      request_video_frame_callback: "requestVideoFrameCallback" in HTMLVideoElement.prototype,
    };
  }

  // -- plugins ----------------------------------------------------------------------------------

  // The participant screen: code + the protocol's fields; starting (or resuming) happens here,
  // so that problems (a completed code, a screened-out code) are shown on this screen.
  class ParticipantPlugin {
    static info = { name: "avhead-participant-screen", version: "1.0.0", parameters: {}, data: {} };
    constructor(jsPsych) { this.jsPsych = jsPsych; }
    trial(display) {
      const fields = P.fields.map((f) => {
        const id = `field-${f.name}`;
        let input;
        if (f.kind === "choice") {
          input = `<select id="${id}" name="${esc(f.name)}"><option value=""></option>` +
            f.choices.map((c) => `<option value="${esc(c)}">${esc(c)}</option>`).join("") + "</select>";
        } else {
          input = `<input id="${id}" name="${esc(f.name)}" type="${f.kind === "int" ? "number" : "text"}"` +
            `${f.kind === "int" ? ' step="1"' : ""}>`;
        }
        return `<label for="${id}">${esc(f.label)}${f.required ? "" : " (optional)"}</label>${input}`;
      }).join("");
      const jq = (window.jatos && jatos.urlQueryParameters) || {};
      const preset = params.get("participant") || params.get("PROLIFIC_PID") || jq.participant ||
        jq.PROLIFIC_PID || "";
      display.innerHTML = `<div class="av-page" id="av-participant"><h1>New participant</h1>
        <p>Your participant code is pseudonymous: do not enter your name or e-mail address.</p>
        <form class="av-form" id="av-form" autocomplete="off">
        <label for="participant">Participant code</label>
        <input id="participant" name="participant" value="${esc(preset || newParticipantId())}">
        ${fields}</form><div class="av-error" id="av-error"></div>
        <button class="av-button jspsych-btn" id="av-start">Start</button></div>`;
      const error = display.querySelector("#av-error");
      const start = display.querySelector("#av-start");
      const submit = async () => {
        error.textContent = "";
        const code = display.querySelector("#participant").value.trim();
        if (!code) { error.textContent = "Enter a participant code."; return; }
        if (!PARTICIPANT_RE.test(code)) {
          error.textContent = "The participant code must be 1-32 letters, digits, '.', '_' or '-' (e.g. P07).";
          return;
        }
        const info = {}; const missing = [];
        for (const f of P.fields) {
          const v = display.querySelector(`#field-${f.name}`).value.trim();
          if (!v) { if (f.required) missing.push(f.label); continue; }
          if (f.kind === "int") {
            if (!/^-?\d+$/.test(v)) { error.textContent = `${f.label}: enter a whole number.`; return; }
            info[f.name] = parseInt(v, 10);
          } else info[f.name] = v;
        }
        if (missing.length) { error.textContent = "Please fill in: " + missing.join(", ") + "."; return; }
        start.disabled = true;
        try {
          await begin(this.jsPsych, code, info);
          try { sessionStorage.setItem("avhead-participant", JSON.stringify({ code, info })); } catch (e) { /* no storage */ }
          display.innerHTML = "";
          this.jsPsych.finishTrial({ participant: code });
        } catch (e) {
          error.textContent = e.message; start.disabled = false;
        }
      };
      start.addEventListener("click", submit);
      // A reload of this tab: the same participant again, straight to where they were.
      let again = null;
      try { again = JSON.parse(sessionStorage.getItem("avhead-participant") || "null"); } catch (e) { again = null; }
      if (again && again.code) {
        display.querySelector("#participant").value = again.code;
        for (const f of P.fields) {
          const v = again.info[f.name];
          if (v !== undefined) display.querySelector(`#field-${f.name}`).value = String(v);
        }
        submit();
      }
      display.querySelector("#av-form").addEventListener("submit", (e) => { e.preventDefault(); submit(); });
    }
  }

  // A resumed sitting: a "Welcome back" screen, no break right at the restart, and no
  // practice-finished screen when it resumes among the main trials.
  function markResumed() {
    S.resumed = true;
    const i = nextIndex();
    S.resumedAtMain = i !== null && S.trials[i].role === "main";
  }

  async function begin(jsPsych, code, info) {
    S.participant = code;
    S.environment = environment();
    if (S.server) {
      const r = await api("api/start", { participant: code, participant_info: info });
      S.info = info;
      if (r.status === "resumed") {
        S.resumed = true; S.session = r.session; S.trials = r.trials;
        S.answered = new Set(r.answered);
        markResumed();
      }
      return;
    }
    const saved = loadLocal();
    if (saved && saved.screenedOut) throw new Error(`Participant ${code} did not pass the screening and cannot take part again.`);
    if (saved && saved.rows && saved.rows.length) {
      S.info = saved.info; S.environment = saved.environment || S.environment;
      for (const row of saved.rows) { S.rows.push(row); jsPsych.data.get().push(Object.assign({}, row)); }
      if (S.rows.some((r) => r.trial_type === "avhead-screening" && r.passed)) {
        S.trials = await AvheadPlan.planSession(P, SITE.clips, code);
        for (const row of S.rows) if (row.trial_type === "avhead-trial") S.answered.add(row.trial);
        if (nextIndex() === null) throw new Error(`Participant ${code} has already completed the session.`);
        markResumed();
      }
      return;
    }
    S.info = info;
  }

  // Runs an async step (screening result, ...) with a message; errors are shown, not swallowed.
  class TaskPlugin {
    static info = { name: "avhead-step", version: "1.0.0",
      parameters: { message: { type: PT.HTML_STRING, default: "" }, run: { type: PT.FUNCTION, default: null } }, data: {} };
    constructor(jsPsych) { this.jsPsych = jsPsych; }
    async trial(display, trial) {
      display.innerHTML = `<div class="av-page"><p>${trial.message}</p><div class="av-error" id="av-error"></div></div>`;
      try { await trial.run(this.jsPsych); display.innerHTML = ""; this.jsPsych.finishTrial({}); } catch (e) {
        display.querySelector("#av-error").textContent = "The experiment stopped: " + e.message;
      }
    }
  }

  // One trial: fixation, the clip with its sound, the response grid, the durable save, feedback.
  class TrialPlugin {
    static info = { name: "avhead-trial-screen", version: "1.0.0", parameters: {}, data: {} };
    constructor(jsPsych) { this.jsPsych = jsPsych; }
    async trial(display) {
      const jsPsych = this.jsPsych;
      const index = nextIndex();
      const t = S.trials[index];
      S.firstOfSitting = false;
      const G = SITE.grid;
      // fixation
      display.innerHTML = `<div class="av-stage" id="av-fixation"><div class="av-fixation">+</div></div>`;
      const src = jsPsych.pluginAPI.getVideoBuffer(t.stimulus_file) || t.stimulus_file;
      const video = document.createElement("video");
      video.className = "av-video"; video.id = "av-clip"; video.preload = "auto";
      video.playsInline = true; video.src = src;
      video.load();
      await sleep(SITE.timing.fixation_ms);
      display.innerHTML = ""; const stage = el(`<div class="av-stage"></div>`);
      stage.appendChild(video); display.appendChild(stage);
      const onset = performance.now();
      const trialOnsetUtc = nowUtc();
      let clipOnset = null; let method = null;
      const ended = new Promise((resolve) => { video.addEventListener("ended", resolve, { once: true }); });
      if ("requestVideoFrameCallback" in video) {
        video.requestVideoFrameCallback((now, meta) => {
          // the first frame's presentation, minus its media time: the clip's start on screen
          clipOnset = meta.presentationTime - onset - 1000 * (meta.mediaTime || 0);
          method = "requestVideoFrameCallback";
        });
      }
      video.addEventListener("playing", () => {
        if (clipOnset === null) { clipOnset = performance.now() - onset; method = "playing-event"; }
      }, { once: true });
      try { await video.play(); } catch (e) {
        display.innerHTML = `<div class="av-page"><h1>The clip cannot play</h1><p>${esc(e.message)}</p>
          <p>Allow sound for this page and reload it: your answers so far are saved.</p></div>`;
        return;
      }
      await ended;
      // response grid
      const [done, total] = progress(t.role);
      const prog = t.role === "practice" ? `Practice ${done + 1} of ${total}` : `Trial ${done + 1} of ${total}`;
      display.innerHTML = responseHtml(G, prog, done, total);
      const shown = performance.now();
      const answer = await new Promise((resolve) => {
        let pendingRow = null;
        const buttons = display.querySelectorAll(".av-cell");
        const mark = () => buttons.forEach((b) => b.classList.toggle("av-selected-row", pendingRow !== null && b.dataset.row === pendingRow));
        buttons.forEach((b) => b.addEventListener("click", () => finish(b.dataset.label, "mouse")));
        const onKey = (ev) => {
          const k = (ev.key || "").toLowerCase();
          if (ev.key === "Backspace") { pendingRow = null; mark(); ev.preventDefault(); return; }
          if (!G.is_grid) {
            const cell = G.cells.flat().find((c) => c.key === k);
            if (cell) finish(cell.label, "key");
            return;
          }
          if (pendingRow !== null) {
            const col = G.columns.find((c) => c.key === k);
            if (col) {
              const cell = G.cells.flat().find((c) => c.row === pendingRow && c.column === col.id);
              if (cell) { finish(cell.label, "key"); return; }
            }
          }
          const row = G.rows.find((r) => r.key === k);
          if (row) { pendingRow = row.id; mark(); }
        };
        let finished = false;
        const finish = (label, input) => {
          if (finished) return; finished = true;
          document.removeEventListener("keydown", onKey);
          buttons.forEach((b) => { b.disabled = true; });
          resolve({ label, input, rt: performance.now() - shown });
        };
        document.addEventListener("keydown", onKey);
      });
      const row = {
        trial_type: "avhead-trial", participant: S.participant, session: S.session || "",
        trial: t.index, role: t.role, main_index: t.main_index, stimulus_id: t.stimulus_id,
        stimulus_file: t.stimulus_file, response: answer.label, rt_ms: Math.round(answer.rt * 1000) / 1000,
        input: answer.input, trial_onset_utc: trialOnsetUtc, response_utc: nowUtc(),
        clip_onset_ms: clipOnset === null ? null : Math.round(clipOnset * 1000) / 1000,
        timing_method: method,
      };
      const saving = display.querySelector("#av-saving");
      if (S.server) {
        const slow = setTimeout(() => { saving.textContent = "Saving…"; }, 300);
        try {
          await apiUntilAcknowledged("api/trial", {
            session: S.session, participant: S.participant, trial: t.index, stimulus_id: t.stimulus_id,
            response: row.response, rt_ms: row.rt_ms, input: row.input,
            trial_onset_utc: row.trial_onset_utc, clip_onset_ms: row.clip_onset_ms,
            timing_method: row.timing_method,
          }, () => { saving.textContent = "Saving… (the connection to the server was lost; retrying)"; });
        } catch (e) {
          clearTimeout(slow);
          display.innerHTML = `<div class="av-page"><h1>The experiment stopped</h1><p>The answer could not be saved: ${esc(e.message)}</p></div>`;
          return;
        }
        clearTimeout(slow);
      }
      S.answered.add(t.index);
      addRow(jsPsych, row);
      saving.textContent = "";
      if (t.role === "practice" && P.practice_feedback) {
        const right = answer.label === t.label;
        display.querySelector("#av-feedback").textContent = right ? "Correct!" : `It was “${P.display[t.label] || t.label}”.`;
        await sleep(1200);
      }
      display.innerHTML = `<div class="av-blank"></div>`;
      await sleep(SITE.timing.blank_ms);
      display.innerHTML = "";
      jsPsych.finishTrial({ avhead_trial: t.index });
    }
  }

  // Buttons as large as the window allows (the Qt app's fonts follow its size too).
  function cellHeight(G) {
    const rows = G.cells.length + (G.is_grid ? 1 : 0);
    return Math.max(36, Math.min(90, Math.floor((window.innerHeight - 280) / rows) - 8));
  }

  function responseHtml(G, prog, done, total) {
    const cols = G.is_grid ? G.columns.length + 1 : Math.max(...G.cells.map((r) => r.length));
    let cells = "";
    if (G.is_grid) {
      cells += `<div></div>` + G.columns.map((c) => `<div class="av-head"><b>${esc(c.text)}</b>${c.key ? `<span class="av-key">key ${esc(c.key.toUpperCase())}</span>` : ""}</div>`).join("");
    }
    G.cells.forEach((row, r) => {
      if (G.is_grid) {
        const h = G.rows[r];
        cells += `<div class="av-head"><b>${esc(h.text)}</b>${h.key ? `<span class="av-key">key ${esc(h.key.toUpperCase())}</span>` : ""}</div>`;
      }
      cells += row.map((c) => `<button class="av-cell" id="response-${esc(c.label)}" data-label="${esc(c.label)}" data-row="${esc(c.row)}">${esc(c.text)}</button>`).join("");
    });
    return `<div class="av-response" id="av-response"><div class="av-prompt">${esc(G.prompt)}</div>
      <div class="av-hint">${esc(G.hint)}</div>
      <div class="av-grid" style="grid-template-columns: repeat(${cols}, auto); --av-h: ${cellHeight(G)}px">${cells}</div>
      <div class="av-feedback" id="av-feedback"></div><div class="av-saving" id="av-saving"></div>
      <div class="av-progress-text">${esc(prog)}</div>
      <div class="av-bar"><div style="width:${total ? (100 * done / total).toFixed(1) : 0}%"></div></div></div>`;
  }

  // -- screening ----------------------------------------------------------------------------------

  const screening = { headphone: [], sound: [] };

  async function submitScreening(jsPsych) {
    const answers = { headphone: screening.headphone.slice(), sound: screening.sound.slice() };
    if (S.server) {
      const r = await apiUntilAcknowledged("api/screening", {
        participant: S.participant, participant_info: S.info, answers, environment: S.environment,
      });
      if (!r.passed) { S.screenedOut = true; return; }
      S.session = r.session; S.trials = r.trials; S.answered = new Set(r.answered || []);
      return;
    }
    const H = SITE.screening.headphone; const W = SITE.screening.sound;
    const nh = answers.headphone.filter((a, i) => a === H.trials[i].answer).length;
    const ns = answers.sound.filter((a, i) => a === W.trials[i].answer).length;
    const passed = nh >= H.min_correct && ns >= W.min_correct;
    addRow(jsPsych, sessionRow());
    addRow(jsPsych, {
      trial_type: "avhead-screening", participant: S.participant,
      headphone_answers_json: JSON.stringify(answers.headphone), sound_answers_json: JSON.stringify(answers.sound),
      headphone_correct: nh, sound_correct: ns, passed, headphone_test: H.test, completed_utc: nowUtc(),
    });
    if (!passed) { S.screenedOut = true; saveLocal(); await saveToHost(jsPsych); return; }
    S.trials = await AvheadPlan.planSession(P, SITE.clips, S.participant);
  }

  // Static hosts: hand jsPsych's data to JATOS, or offer it as a JSON download.
  async function saveToHost(jsPsych) {
    if (S.server) return;
    const json = jsPsych.data.get().json();
    if (window.jatos && typeof jatos.submitResultData === "function") {
      await jatos.submitResultData(json);
      return;
    }
    if (params.get("download") !== "0") {
      jsPsych.data.get().localSave("json", `avhead-${P.name}-${S.participant}.json`);
    }
  }

  // -- the timeline -------------------------------------------------------------------------------

  function page(title, body) {
    return `<div class="av-page"><h1>${esc(title)}</h1><p>${esc(body)}</p></div>`;
  }

  function buildTimeline(jsPsych) {
    const needsScreening = () => !S.resumed && !S.screenedOut;
    const H = SITE.screening.headphone; const W = SITE.screening.sound;
    const screeningNodes = {
      conditional_function: needsScreening,
      timeline: [
        {
          type: jsPsychHtmlButtonResponse,
          stimulus: `<div class="av-page" id="av-calibration"><h1>Sound level</h1>
            <p>Please put on headphones now and sit in a quiet room.</p>
            <p>Press play: this is the background noise of the experiment at its loudest. Set your computer's volume so that the noise is clearly audible and comfortable, never unpleasant. Do not change the volume afterwards.</p>
            <audio id="av-noise" controls loop src="${esc(SITE.screening.calibration)}"></audio></div>`,
          choices: ["The level is set: continue"],
          button_html: (choice) => `<button class="jspsych-btn av-button">${choice}</button>`,
          on_finish: () => { const a = document.getElementById("av-noise"); if (a) a.pause(); },
          data: { avhead_screen: "calibration" },
        },
        {
          type: jsPsychHtmlButtonResponse,
          stimulus: page("Headphone check", `You will hear ${H.trials.length} times three tones. Each time, choose the tone that is the SOFTEST (quietest). This check only works with headphones.`),
          choices: ["Start the headphone check"],
        },
        {
          timeline: [{
            type: jsPsychAudioButtonResponse,
            stimulus: jsPsych.timelineVariable("file"),
            choices: H.choices,
            prompt: () => `<div class="av-page av-screen-prompt"><p><b>Headphone check, ${screening.headphone.length + 1} of ${H.trials.length}</b></p><p>Which of the three tones was the softest? The buttons work once the tones have played.</p></div>`,
            response_allowed_while_playing: false,
            on_finish: (data) => { screening.headphone.push(data.response); },
            data: { avhead_screen: "headphone" },
          }],
          timeline_variables: H.trials,
        },
        {
          type: jsPsychHtmlButtonResponse,
          stimulus: page("Sound check", `You will hear ${W.trials.length} spoken words. Choose each one.`),
          choices: ["Start the sound check"],
        },
        {
          timeline: [{
            type: jsPsychAudioButtonResponse,
            stimulus: jsPsych.timelineVariable("file"),
            choices: () => jsPsych.evaluateTimelineVariable("choices").map((c) => c.text),
            prompt: () => `<div class="av-page av-screen-prompt"><p><b>Sound check, ${screening.sound.length + 1} of ${W.trials.length}</b></p><p>Which word did you hear?</p></div>`,
            response_allowed_while_playing: false,
            on_finish: (data) => {
              const choices = jsPsych.evaluateTimelineVariable("choices");
              screening.sound.push(choices[data.response].label);
            },
            data: { avhead_screen: "sound" },
          }],
          timeline_variables: W.trials,
        },
        { type: TaskPlugin, message: "Checking…", run: submitScreening },
      ],
    };
    const screenedOut = {
      conditional_function: () => S.screenedOut,
      timeline: [{
        type: jsPsychHtmlButtonResponse,
        stimulus: `<div class="av-page" id="av-screened-out"><h1>Thank you</h1><p>This experiment needs headphones and clearly audible sound, and the checks did not confirm them. You cannot continue, but thank you for your time. You may close this page.</p></div>`,
        choices: [],
        on_load: () => { document.title = "Thank you"; },
      }],
    };
    const instructions = {
      conditional_function: () => !S.screenedOut,
      timeline: [{
        type: jsPsychHtmlButtonResponse,
        stimulus: () => {
          let text = P.instructions;
          let title = "Instructions";
          if (S.resumed) {
            const [done, total] = progress("main");
            title = "Welcome back";
            text = `${text}\n\nYou have answered ${done} of ${total} trials; we continue from there.`;
          }
          return `<div class="av-page" id="av-instructions"><h1>${esc(title)}</h1><p>${esc(text)}\n\n${esc(SITE.grid.keys_text)}</p></div>`;
        },
        choices: () => [S.trials[nextIndex()] && S.trials[nextIndex()].role === "practice" ? "Start the practice" : "Start"],
        data: { avhead_screen: "instructions" },
      }],
    };
    const preload = {
      conditional_function: () => !S.screenedOut && nextIndex() !== null,
      timeline: [{
        type: jsPsychPreload,
        video: () => S.trials.filter((t) => !S.answered.has(t.index)).map((t) => t.stimulus_file),
        message: "<p>Loading the clips…</p>",
        show_progress_bar: true,
        max_load_time: 120000,
      }],
    };
    const practiceDone = {
      conditional_function: () => {
        const i = nextIndex();
        if (i === null || S.practiceDoneShown) return false;
        const t = S.trials[i];
        const prev = i > 0 ? S.trials[i - 1] : null;
        const show = t.role === "main" && prev && prev.role === "practice" && !S.resumedAtMain;
        if (t.role === "main") S.practiceDoneShown = true;
        return Boolean(show);
      },
      timeline: [{
        type: jsPsychHtmlButtonResponse,
        stimulus: `<div class="av-page" id="av-practice-done"><h1>Practice finished</h1><p>The experiment starts now. From here on there is no feedback.</p></div>`,
        choices: ["Start the experiment"],
      }],
    };
    const breakScreen = {
      conditional_function: () => {
        const i = nextIndex();
        return i !== null && S.trials[i].break_before && !S.firstOfSitting;
      },
      timeline: [{
        type: jsPsychHtmlButtonResponse,
        stimulus: () => {
          const [done, total] = progress("main");
          return `<div class="av-page" id="av-break"><h1>Break</h1><p>You have completed ${done} of ${total} trials.\nTake a rest; continue when you are ready.</p></div>`;
        },
        choices: ["Continue"],
        on_finish: () => {
          const i = nextIndex();
          if (S.server) api("api/event", { session: S.session, kind: "break", detail: `before main trial ${S.trials[i].main_index}` }).catch(() => {});
        },
      }],
    };
    const trials = {
      conditional_function: () => !S.screenedOut && nextIndex() !== null,
      timeline: [practiceDone, breakScreen, { type: TrialPlugin }],
      loop_function: () => nextIndex() !== null,
    };
    const end = {
      conditional_function: () => !S.screenedOut,
      timeline: [
        { type: TaskPlugin, message: "Saving…", run: saveToHost },
        {
          type: jsPsychHtmlButtonResponse,
          stimulus: () => `<div class="av-page" id="av-end"><h1>Thank you!</h1><p>The session is complete (${S.trials.length} trials). You may leave now.</p></div>`,
          choices: [],
          on_load: () => { document.title = "Thank you!"; },
        },
      ],
    };
    return [{ type: ParticipantPlugin }, screeningNodes, screenedOut, instructions, preload, trials, end];
  }

  async function main() {
    S.server = await detectServer();
    const jsPsych = initJsPsych({});
    window.avheadJsPsych = jsPsych;
    window.avheadState = S;
    const timeline = buildTimeline(jsPsych);
    await jsPsych.run(timeline);
  }

  // Under JATOS, start once jatos.js is ready (its URL parameters, submitResultData).
  window.addEventListener("load", () => {
    if (window.jatos && typeof jatos.onLoad === "function") jatos.onLoad(() => { main(); });
    else main();
  });
})();
