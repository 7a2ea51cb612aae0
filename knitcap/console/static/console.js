/* knitcap console: the htmx extension "knitcap" that speaks the JSON API, and the renderer of the
   console state. Every request is an htmx request to /api/...; placeholders in hx-post paths
   ({job}, {next}, {session}, {evaluation}) are filled from the latest state. */
(function () {
  "use strict";
  let state = null;
  const figVersion = {};

  function $(id) { return document.getElementById(id); }
  function fmt(x, digits) { return (x === null || x === undefined) ? "–" : Number(x).toFixed(digits === undefined ? 3 : digits); }
  function setText(id, text) { const el = $(id); if (el && el.textContent !== text) el.textContent = text; }
  function enable(id, on) { const el = $(id); if (el) el.disabled = !on; }
  function show(id, on) { const el = $(id); if (el) el.hidden = !on; }

  function showError(text) {
    const el = $("error");
    el.textContent = text;
    el.hidden = !text;
    if (text) { clearTimeout(showError.timer); showError.timer = setTimeout(function () { el.hidden = true; }, 8000); }
  }

  // "0.4", "pi/8", "3*pi/8", "π/4", "1/3", "1e-3": a number as people write it; anything else is
  // sent as typed, and the server says what is wrong with it
  function number(text) {
    const t = String(text).trim().toLowerCase().replace(/π/g, "pi").replace(/\s+/g, "");
    if (/^[-+]?(\d+\.?\d*|\.\d+)(e[-+]?\d+)?$/.test(t)) return Number(t);
    const m = /^([-+]?(?:\d+\.?\d*|\.\d+))?\*?(pi)?(?:\/((?:\d+\.?\d*|\.\d+)))?$/.exec(t);
    if (m && (m[1] || m[2])) {
      const a = m[1] === undefined ? 1 : Number(m[1]);
      return a * (m[2] ? Math.PI : 1) / (m[3] === undefined ? 1 : Number(m[3]));
    }
    return text;
  }

  // the set-up form, from GET /api/session-params (knitcap.learn.config): every parameter of a
  // session, every learner and the parameters each takes, each default as people write it
  function field(p) {
    const label = document.createElement("label");
    let bounds = "";
    if (p.minimum !== null || p.maximum !== null) {
      bounds = " " + (p.exclusive_minimum ? "(" : "[") + (p.minimum === null ? "-∞" : p.minimum) + ", " +
        (p.maximum === null ? "∞" : p.maximum) + (p.exclusive_maximum ? ")" : "]");
    }
    label.title = p.help + bounds;
    label.appendChild(document.createTextNode(p.name + " "));
    let input;
    if (p.choices) {
      input = document.createElement("select");
      for (const c of p.choices) {
        const o = document.createElement("option");
        o.value = c; o.textContent = c; o.selected = c === p.default;
        input.appendChild(o);
      }
    } else {
      input = document.createElement("input");
      input.type = "text";
      input.inputMode = "decimal";
      input.placeholder = p.default_text;
      input.dataset.kind = p.kind;
    }
    input.name = p.name;
    label.appendChild(input);
    return label;
  }

  function showLearner() {
    const chosen = $("surrogate").value;
    for (const fs of document.querySelectorAll("#surrogate-fields fieldset")) {
      const on = fs.dataset.surrogate === chosen;
      fs.hidden = !on;
      fs.disabled = !on; // a hidden learner's parameters are not sent
    }
  }

  function buildSetup(spec) {
    const select = $("surrogate");
    select.replaceChildren();
    for (const s of spec.surrogates) {
      const o = document.createElement("option");
      o.value = s.name; o.textContent = s.name + " · " + s.description; o.selected = s.default;
      select.appendChild(o);
    }
    const common = $("session-fields");
    const own = $("surrogate-fields");
    common.replaceChildren(); own.replaceChildren();
    for (const p of spec.params) {
      if (p.name === "surrogate") continue;
      if (!p.surrogates.length) common.appendChild(field(p));
    }
    for (const s of spec.surrogates) {
      const fs = document.createElement("fieldset");
      fs.dataset.surrogate = s.name;
      const legend = document.createElement("legend");
      legend.textContent = s.name + " parameters";
      fs.appendChild(legend);
      const mine = spec.params.filter(function (p) { return p.surrogates.indexOf(s.name) >= 0; });
      if (!mine.length) continue;
      for (const p of mine) fs.appendChild(field(p));
      own.appendChild(fs);
    }
    select.addEventListener("change", showLearner);
    showLearner();
  }

  function row(cells) {
    const tr = document.createElement("tr");
    for (const c of cells) {
      const td = document.createElement("td");
      if (c instanceof Node) td.appendChild(c); else td.textContent = c;
      tr.appendChild(td);
    }
    return tr;
  }

  function renderSessions(list) {
    const body = document.querySelector("#session-table tbody");
    body.replaceChildren();
    for (const s of list) {
      const b = document.createElement("button");
      b.textContent = s.status === "finished" ? "open" : "resume";
      b.setAttribute("hx-post", "/api/sessions/" + s.id + "/open");
      b.setAttribute("hx-swap", "none");
      b.id = "open-" + s.id;
      body.appendChild(row([String(s.id), s.status + (s.stop_reason ? " (" + s.stop_reason + ")" : ""),
        String(s.rollouts), String(s.n_controls), fmt(s.sigma0), b]));
    }
    htmx.process(body);
  }

  function renderFigures(st) {
    for (const name of ["reward", "paths", "head"]) {
      const img = $("fig-" + name);
      const v = (st.session ? st.session.id : 0) + "-" + st.version;
      if (figVersion[name] !== v) {
        figVersion[name] = v;
        img.src = "/api/figures/" + name + ".svg?v=" + encodeURIComponent(v);
        img.dataset.version = v;
      }
    }
  }

  function render(st) {
    state = st;
    document.body.dataset.phase = st.phase;
    setText("message", st.message || "");
    const d = st.driver || {};
    setText("driver-line", "robot: " + (d.driver || "?") + (d.world ? " (" + d.world + " world" + (d.speed ? ", speed ×" + d.speed : "") + ")" : "") + " · " + (d.state || ""));
    const setup = st.phase === "setup" || document.body.dataset.setup === "1";
    show("setup", setup);
    show("cancel-setup", !!st.session);
    show("robot", !!st.session && !setup);
    show("figures", !!st.session && !setup);
    if (!st.session) { setText("session-line", "no session: set one up or resume one"); return; }
    const s = st.session;
    setText("session-line", "session " + s.id + " · generation " + (s.generation + 1) + (s.finished ? " (finished: " + s.stop_reason + ")" : "") +
      " · " + s.rollouts + " rollouts labelled · λ = " + s.lambda + " · N = " + s.n_controls + " · best f = " + fmt(s.best_f));
    const job = st.job;
    const moving = st.phase === "preparing" || st.phase === "running";
    const cur = job || st.next;
    if (cur) {
      setText("job-title", cur.kind === "trial" ? "evaluation " + cur.evaluation + ", trial " + cur.trial :
        "rollout " + cur.rollout_id + " (generation " + cur.generation + ", " + (cur.position + 1) + " of the batch)");
    } else {
      setText("job-title", s.finished ? "learning finished" : "no rollout");
    }
    const phaseText = {
      ready: "place the cap in the robot's hands, then Run",
      preparing: "moving to the start pose…",
      running: "RUNNING: press STOP the moment the cap slips",
      label: "label the rollout",
      finished: "the stop rule fired (" + (s.stop_reason || "") + "): run the evaluation",
      evaluating: "evaluation: place the cap, then Run the next trial",
    }[st.phase] || st.phase;
    setText("job-phase", phaseText + (cur && cur.note && !job ? " · " + cur.note : ""));
    const theta = job ? job.theta : null;
    $("theta-bar").style.width = (theta === null || theta === undefined ? 0 : Math.max(0, Math.min(1, theta / Math.PI)) * 100) + "%";
    setText("theta-text", "θ = " + fmt(theta) + " rad" + (job && job.execution && job.execution.theta_stop !== null ? " · stopped at θ = " + fmt(job.execution.theta_stop) : ""));
    const evs = (job && job.execution) ? job.execution.events : (moving ? d.events || [] : []);
    const ul = $("events");
    const evText = evs.filter(function (e) { return e.kind !== "info"; }).map(function (e) { return e.kind + (e.theta !== null ? " at θ = " + fmt(e.theta) : "") + (e.message ? ": " + e.message : ""); });
    if (ul.dataset.text !== evText.join("|")) {
      ul.dataset.text = evText.join("|");
      ul.replaceChildren(...evText.map(function (t) { const li = document.createElement("li"); li.textContent = t; return li; }));
    }
    const sim = job && job.simulated;
    setText("sim-hint", sim ? "the simulation saw: " + sim.outcome + (sim.theta_fail !== null ? " at θ = " + fmt(sim.theta_fail) : "") : "");
    const stopped = !!(job && job.execution && job.execution.stopped);
    enable("run", (st.phase === "ready" || st.phase === "evaluating") && !!st.next);
    enable("retry", st.phase === "label");
    enable("label-failed", st.phase === "label");
    enable("label-successful", st.phase === "label" && !stopped);
    enable("label-perfect", st.phase === "label" && !stopped);
    $("run").textContent = st.phase === "evaluating" ? "Run next trial" : "Run next rollout";
    // the queue
    const ev = st.evaluation;
    const evalOpen = !!(ev && !ev.closed);
    const body = document.querySelector("#queue tbody");
    const rows = evalOpen ? ev.jobs.map(function (j) { return [String(j.trial), "trial " + j.trial, j.phase, j.label || "", fmt(j.theta_fail), ""]; }) :
      st.queue.map(function (q) { return [String(q.position + 1), String(q.rollout_id), q.phase, q.label || "", fmt(q.theta_fail), fmt(q.f)]; });
    const text = JSON.stringify(rows);
    if (body.dataset.text !== text) {
      body.dataset.text = text;
      body.replaceChildren(...rows.map(row));
    }
    setText("queue-title", evalOpen ? "evaluation " + ev.id + " (" + ev.policy + " policy)" : "generation " + (s.generation + 1) + " queue");
    if (ev) {
      setText("evaluation-text", "evaluation " + ev.id + ": " + ev.labelled + " of " + ev.trials + " trials · perfect " + ev.tally.perfect +
        " · successful " + ev.tally.successful + " · failed " + ev.tally.failed + (ev.closed ? " (closed)" : ""));
    }
    enable("evaluate", !evalOpen && !moving && st.phase !== "label" && s.rollouts > 0);
    enable("close-evaluation", evalOpen && !moving);
    enable("export", !moving);
    renderFigures(st);
  }

  htmx.defineExtension("knitcap", {
    onEvent: function (name, evt) {
      if (name === "htmx:configRequest") {
        const dt = evt.detail;
        dt.headers["X-Knitcap-Request"] = "1"; // every write but STOP needs it; no other origin can send it
        dt.headers["Content-Type"] = "application/json";
        dt.headers["Accept"] = "application/json";
        const fill = {
          "{job}": state && state.job ? state.job.path : null,
          "{next}": state && state.next ? state.next.path : null,
          "{session}": state && state.session ? "/api/sessions/" + state.session.id : null,
          "{evaluation}": state && state.evaluation ? "/api/evaluations/" + state.evaluation.id : null,
        };
        for (const key in fill) {
          if (dt.path.indexOf(key) >= 0) {
            if (!fill[key]) { evt.preventDefault(); return; }
            dt.path = dt.path.replace(key, fill[key]);
          }
        }
      } else if (name === "htmx:afterRequest") {
        const xhr = evt.detail.xhr;
        let data = null;
        try { data = JSON.parse(xhr.responseText); } catch (e) { data = null; }
        if (!evt.detail.successful) {
          showError(data && data.detail ? (typeof data.detail === "string" ? data.detail : JSON.stringify(data.detail)) : "request failed (" + xhr.status + ")");
          return;
        }
        const elt = evt.detail.elt;
        if (elt && elt.id !== "poller" && elt.id !== "sessions") showError("");
        if (Array.isArray(data)) { renderSessions(data); return; }
        if (data && data.state) {
          if (data.files) setText("export-text", "exported to " + data.folder + ": " + data.files.join(", "));
          data = data.state;
        }
        if (data && data.version !== undefined) {
          if (elt && (elt.id === "create" || elt.id === "setup-form" || (elt.id || "").indexOf("open-") === 0)) document.body.dataset.setup = "0";
          render(data);
        }
      } else if (name === "htmx:sendError") {
        showError("the console server does not answer");
      }
    },
    encodeParameters: function (xhr, parameters, elt) {
      xhr.overrideMimeType("text/json");
      const obj = {};
      parameters.forEach(function (value, key) {
        if (value === "" || value === null || value === undefined) return;
        if (key === "head") { obj[key] = JSON.parse(value); return; }
        const input = elt && elt.querySelector ? elt.querySelector("[name='" + key + "']") : null;
        const kind = input && input.dataset ? input.dataset.kind : null;
        obj[key] = (kind === "int" || kind === "float") ? number(value) : value;
      });
      return JSON.stringify(obj);
    },
  });

  document.addEventListener("keydown", function (e) {
    if (e.code !== "Space" && e.key !== " ") return;
    const tag = (e.target && e.target.tagName) || "";
    if (tag === "INPUT" || tag === "TEXTAREA" || tag === "SELECT") return;
    e.preventDefault();
    if (!e.repeat) htmx.trigger($("stop"), "stop-press");
  });
  document.addEventListener("keyup", function (e) {
    if (e.code === "Space" || e.key === " ") {
      const tag = (e.target && e.target.tagName) || "";
      if (tag !== "INPUT" && tag !== "TEXTAREA" && tag !== "SELECT") e.preventDefault();
    }
  });
  document.addEventListener("DOMContentLoaded", function () {
    fetch("/api/session-params", { headers: { Accept: "application/json" }, credentials: "same-origin" })
      .then(function (r) { return r.json(); })
      .then(buildSetup)
      .catch(function () { showError("cannot read the session parameters from the console"); });
    $("head-file").addEventListener("change", function () {
      const file = this.files && this.files[0];
      if (!file) { $("head-json").value = ""; return; }
      const reader = new FileReader();
      reader.onload = function () {
        try { JSON.parse(reader.result); $("head-json").value = reader.result; showError(""); }
        catch (err) { $("head-json").value = ""; showError(file.name + " is not JSON"); }
      };
      reader.readAsText(file);
    });
    $("new-session").addEventListener("click", function () {
      document.body.dataset.setup = "1";
      htmx.trigger(document.body, "refresh-sessions");
      if (state) render(state);
    });
    $("cancel-setup").addEventListener("click", function () {
      document.body.dataset.setup = "0";
      if (state) render(state);
    });
    document.addEventListener("click", function (e) {
      if (e.target && e.target.tagName === "BUTTON" && e.target.id !== "stop") e.target.blur();
    });
  });
  window.knitcapState = function () { return state; };
})();
