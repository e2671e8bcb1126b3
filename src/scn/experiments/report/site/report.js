// scn report --html: the page's behaviour. The data are the JSON in #scn-data (written by
// scn.experiments.report.html); plotly.js draws the charts; nothing is fetched.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("scn-data").textContent);
  const el = (tag, attrs, ...kids) => {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "on") for (const [ev, f] of Object.entries(v)) e.addEventListener(ev, f);
      else if (v !== null && v !== undefined && v !== false) e.setAttribute(k, v === true ? "" : v);
    }
    for (const k of kids.flat()) e.append(k instanceof Node ? k : document.createTextNode(k));
    return e;
  };
  const PLOT = { responsive: true, displaylogo: false };
  const isDriving = (id) => id.startsWith("scn/") && !id.endsWith("BulletEnv-v0");
  const isAtari = (id) => id.endsWith("NoFrameskip-v4") || id.startsWith("ALE/");

  // -- numbers ---------------------------------------------------------------------------
  function fmt(v, col) {
    if (v === null || v === undefined) return "";
    if (typeof v === "boolean") return v ? "yes" : "no";
    if (typeof v !== "number") return String(v);
    if (col.endsWith("_p")) return v.toFixed(3);
    if (Number.isInteger(v)) return v.toLocaleString("en-US");
    if (col.endsWith("percent")) return v.toFixed(1) + "%";
    return Math.abs(v) >= 100 ? v.toFixed(1) : v.toPrecision(3);
  }
  const ci = (lo, hi, col) => (lo === null || hi === null) ? "" :
    `[${fmt(lo, col)}, ${fmt(hi, col)}]`;

  // -- sortable, filterable tables ---------------------------------------------------------
  // columns: [{key, label, value(row), cell(row) -> text | Node, text: bool}]
  function table(columns, rows, id) {
    const tbody = el("tbody");
    const heads = columns.map((c, i) => el("th", { class: c.text ? "text" : null, title: c.key,
                                                    on: { click: () => sortBy(i) } }, c.label));
    let order = rows.map((r, i) => i), sorted = -1, desc = false;
    const trs = rows.map((r) => el("tr", {}, columns.map((c) => {
      const v = c.cell ? c.cell(r) : fmt(c.value(r), c.key);
      return el("td", { class: c.text ? "text" : null }, v);
    })));
    function draw() { tbody.replaceChildren(...order.map((i) => trs[i])); }
    function sortBy(i) {
      desc = sorted === i ? !desc : false;
      sorted = i;
      const key = (r) => columns[i].value(r);
      order.sort((a, b) => {
        const x = key(rows[a]), y = key(rows[b]);
        if (x === null || x === undefined) return 1;
        if (y === null || y === undefined) return -1;
        const c = typeof x === "number" && typeof y === "number" ? x - y :
          String(x).localeCompare(String(y), "en", { numeric: true });
        return desc ? -c : c;
      });
      heads.forEach((h, j) => h.className = (columns[j].text ? "text " : "") +
                     (j === i ? (desc ? "sorted-desc" : "sorted-asc") : ""));
      draw();
    }
    const filter = el("input", { class: "filter", type: "search", placeholder: "filter rows",
      on: { input: (e) => {
        const q = e.target.value.toLowerCase();
        trs.forEach((tr) => tr.hidden = q && !tr.textContent.toLowerCase().includes(q));
      } } });
    draw();
    return el("div", { id }, filter,
              el("div", { class: "scroll" }, el("table", {}, el("thead", {}, el("tr", {}, heads)),
                                                tbody)));
  }
  // a {columns, rows} table of report.md, every column as it is
  function plainColumns(t) {
    return t.columns.map((key, i) => ({ key, label: key.replaceAll("_", " "),
      value: (r) => r[i], text: t.rows.some((r) => typeof r[i] === "string") }));
  }

  // -- views ---------------------------------------------------------------------------------
  const VIEWS = [["curves", "Learning curves"], ["table1", "Table 1"], ["table2", "Table 2"],
                 ["table3", "Table 3"], ["tables", "All tables"], ["runs", "Runs"]];
  const drawn = {};
  function show(name) {
    for (const [v] of VIEWS) {
      document.getElementById("view-" + v).classList.toggle("active", v === name);
      document.getElementById("nav-" + v).classList.toggle("active", v === name);
    }
    if (!drawn[name]) { drawn[name] = true; BUILD[name](); }
    if (location.hash !== "#" + name) history.replaceState(null, "", "#" + name);
  }

  // -- learning curves -----------------------------------------------------------------------
  const algos = Object.keys(D.curves);
  const state = { algo: algos.includes("ppo") ? "ppo" : algos[0], x: "steps", y: "linear",
                  seeds: true, band: true, policies: null, hidden: new Set() };

  function defaultPolicies(algo) {
    const all = new Set(Object.values(D.curves[algo]).flatMap((e) => Object.keys(e.policies)));
    const pair = ["scn-16", "mlp-64"].filter((p) => all.has(p));
    return new Set(all.size > 4 && pair.length === 2 ? pair : all);
  }
  const rgba = (hex, a) => `rgba(${parseInt(hex.slice(1, 3), 16)},${parseInt(hex.slice(3, 5), 16)},` +
    `${parseInt(hex.slice(5, 7), 16)},${a})`;

  function traces(env) {
    const out = [];
    const hours = (w) => w.map((v) => v === null ? null : v / 3600);
    for (const [p, c] of Object.entries(env.policies)) {
      if (!state.policies.has(p)) continue;
      const colour = D.colours[p] || "#444444";
      const x = state.x === "steps" ? env.x : hours(c.wall);
      const n = c.seeds.length;
      if (state.band) {
        const keep = x.map((v, i) => v !== null && c.mean[i] !== null && c.std[i] !== null);
        const xs = x.filter((v, i) => keep[i]);
        const up = c.mean.map((m, i) => m + c.std[i]).filter((v, i) => keep[i]);
        const lo = c.mean.map((m, i) => m - c.std[i]).filter((v, i) => keep[i]);
        out.push({ x: xs.concat(xs.slice().reverse()), y: up.concat(lo.reverse()),
                   fill: "toself", fillcolor: rgba(colour, 0.18), line: { width: 0 },
                   hoverinfo: "skip", showlegend: false, legendgroup: p, type: "scatter" });
      }
      out.push({ x, y: c.mean, name: `${p} (n=${n})`, legendgroup: p, type: "scatter",
                 mode: "lines", line: { color: colour, width: 2 },
                 hovertemplate: `${p} mean: %{y:.4g}<extra></extra>` });
      if (state.seeds) {
        for (const s of c.seeds) {
          if (state.hidden.has(s.seed)) continue;
          out.push({ x: state.x === "steps" ? env.x : hours(s.wall), y: s.y, type: "scatter",
                     mode: "lines", name: `${p} seed ${s.seed}`, legendgroup: p,
                     showlegend: false, opacity: 0.45, line: { color: colour, width: 1 },
                     hovertemplate: `${p} seed ${s.seed}: %{y:.4g}<extra></extra>` });
        }
      }
    }
    return out;
  }

  function drawCurves() {
    const box = document.getElementById("curve-charts");
    for (const div of box.children) Plotly.purge(div);
    box.replaceChildren();
    for (const [envId, env] of Object.entries(D.curves[state.algo])) {
      const div = el("div", { class: "chart", "data-env": envId });
      box.append(div);
      Plotly.newPlot(div, traces(env), {
        title: { text: `${env.task} (${state.algo})`, font: { size: 14 }, x: 0.02,
                 xanchor: "left" },
        height: 350, margin: { l: 60, r: 10, t: 40, b: 80 },
        xaxis: { title: { text: state.x === "steps" ? "env steps" : "wall time (h)" } },
        yaxis: { title: { text: "episodic return" }, type: state.y },
        legend: { orientation: "h", y: -0.3, groupclick: "togglegroup", font: { size: 11 } },
      }, PLOT);
    }
    window.scnReport.charts = box.children.length;
  }

  function curveControls() {
    const box = document.getElementById("curve-controls");
    const radio = (name, value, label) => el("label", {}, el("input", {
      type: "radio", name, value, checked: state[name] === value,
      on: { change: () => { state[name] = value; drawCurves(); } } }), " " + label);
    const check = (label, on, change, swatch) => el("label", {}, el("input", {
      type: "checkbox", checked: on, on: { change: (e) => { change(e.target.checked); drawCurves(); } }
    }), " ", swatch ? el("span", { class: "swatch", style: `background:${swatch}` }) : "", label);
    const env = Object.values(D.curves[state.algo]);
    const policies = [...new Set(env.flatMap((e) => Object.keys(e.policies)))];
    const seeds = [...new Set(env.flatMap((e) => Object.values(e.policies)
      .flatMap((c) => c.seeds.map((s) => s.seed))))].sort((a, b) => a - b);
    const algo = el("select", { id: "algo", on: { change: (e) => {
      state.algo = e.target.value; state.policies = defaultPolicies(state.algo);
      curveControls(); drawCurves(); } } },
      algos.map((a) => el("option", { value: a, selected: a === state.algo }, a)));
    box.replaceChildren(
      el("label", {}, "algo ", algo),
      el("span", { class: "group" }, "x:", radio("x", "steps", "env steps"),
         radio("x", "wall", "wall time")),
      el("span", { class: "group" }, "y:", radio("y", "linear", "linear"),
         radio("y", "log", "log (returns > 0 only)")),
      el("span", { class: "group" }, check("mean ± 1 std", state.band, (v) => state.band = v),
         check("each seed", state.seeds, (v) => state.seeds = v)),
      el("span", { class: "group", id: "seed-toggles" }, "seeds:",
         seeds.map((s) => check(String(s), !state.hidden.has(s),
                                (v) => v ? state.hidden.delete(s) : state.hidden.add(s)))),
      el("span", { class: "group", id: "policy-toggles" }, "policies:",
         policies.map((p) => check(p, state.policies.has(p),
                                   (v) => v ? state.policies.add(p) : state.policies.delete(p),
                                   D.colours[p]))));
  }

  // -- Tables 1 to 3: SCN against MLP, with section 2's statistics ------------------------------
  const VS = D.tables.scn_vs_mlp;
  const vsRows = VS ? VS.rows.map((r) => Object.fromEntries(VS.columns.map((c, i) => [c, r[i]])))
    : [];
  const METRICS = [["final", "final"], ["average", "average"], ["curve", "curve average"]];
  function vsColumns() {
    const cols = [
      { key: "task", label: "task", value: (r) => r.task, text: true },
      { key: "algo", label: "algo", value: (r) => r.algo, text: true },
      { key: "comparison", label: "comparison", value: (r) => r.comparison, text: true },
      { key: "scn_policy", label: "SCN", value: (r) => r.scn_policy, text: true },
      { key: "mlp_policy", label: "MLP", value: (r) => r.mlp_policy, text: true },
      { key: "seeds", label: "seeds", value: (r) => r.seeds }];
    for (const [m, label] of METRICS) {
      const pct = `${m}_improvement_percent`;
      cols.push({ key: `${m}_scn`, label: `${label} SCN`, value: (r) => r[`${m}_scn`] },
        { key: `${m}_mlp`, label: `${label} MLP`, value: (r) => r[`${m}_mlp`] },
        { key: pct, label: "SCN vs MLP", value: (r) => r[pct], cell: (r) => el("span", {
          class: r[pct] > 0 && r[`${m}_p`] < 0.05 ? "better" :
            r[pct] < 0 && r[`${m}_p`] < 0.05 ? "worse" : null }, fmt(r[pct], pct)) },
        { key: `${m}_diff`, label: "SCN − MLP 95% CI", value: (r) => r[`${m}_diff_low`],
          cell: (r) => ci(r[`${m}_diff_low`], r[`${m}_diff_high`], "diff") },
        { key: `${m}_p`, label: "p", value: (r) => r[`${m}_p`] });
    }
    return cols;
  }
  function forest(rows, div) {
    const label = (r) => `${r.task} ${r.algo}` + (r.comparison.startsWith("best") ? "" :
                                                   ` (${r.comparison})`);
    const data = METRICS.map(([m, name], k) => {
      const scale = (v, r) => v === null || !r[`${m}_mlp`] ? null : 100 * v / Math.abs(r[`${m}_mlp`]);
      const mid = rows.map((r) => r[`${m}_improvement_percent`]);
      return { type: "scatter", mode: "markers", name, y: rows.map(label), x: mid,
               marker: { size: 8, symbol: ["circle", "square", "diamond"][k] },
               offsetgroup: m, error_x: { type: "data", symmetric: false,
                 array: rows.map((r, i) => mid[i] === null ? null :
                                 scale(r[`${m}_diff_high`], r) - mid[i]),
                 arrayminus: rows.map((r, i) => mid[i] === null ? null :
                                      mid[i] - scale(r[`${m}_diff_low`], r)) },
               hovertemplate: `%{y} ${name}: %{x:.1f}%<extra></extra>` };
    });
    Plotly.newPlot(div, data, {
      height: 120 + 28 * rows.length, margin: { l: 230, r: 20, t: 40, b: 45 },
      title: { text: "SCN − MLP as % of |MLP|, bootstrap 95% interval over seeds",
               font: { size: 14 } },
      xaxis: { title: { text: "%" }, zeroline: true, zerolinecolor: "#888" },
      yaxis: { autorange: "reversed" }, scattermode: "group",
      legend: { orientation: "h", y: 1.02, x: 1, xanchor: "right", yanchor: "bottom" },
    }, PLOT);
  }
  function vsView(name, title, note, keep) {
    const box = document.getElementById("view-" + name);
    const rows = vsRows.filter(keep);
    box.append(el("h2", {}, title), el("p", { class: "note" }, note));
    if (!rows.length) {
      box.append(el("p", { class: "note empty" }, "No runs of this table in this report."));
      return;
    }
    box.append(table(vsColumns(), rows, name + "-table"));
    const div = el("div", { class: "wide forest" });
    box.append(div);
    forest(rows, div);
  }
  const STATS = "Means over the seeds both sides ran. SCN − MLP 95% CI: the bootstrap interval " +
    "of the difference of the means over seeds; p: the exact permutation p over seeds " +
    "(two-sided); bold green / red: SCN ahead / behind at p < 0.05. Final: the last 100 " +
    "training episodes; average: every training episode; curve average: the mean over " +
    "iterations of the 100-episode moving average (the paper's average reward). Click a " +
    "header to sort.";

  const BUILD = {
    curves() { state.policies = defaultPolicies(state.algo); curveControls(); drawCurves(); },
    table1() {
      vsView("table1", "Table 1: MuJoCo and Roboschool, best SCN against best MLP",
             "Per task and algo the best size of each family by mean final reward (and, where " +
             "both ran, the paper's SCN-16 against MLP-64). " + STATS,
             (r) => !isDriving(r.env_id) && !isAtari(r.env_id));
    },
    table2() {
      vsView("table2", "Table 2: the driving scenarios",
             "scn/UnprotectedLeftTurn-v1 and scn/Merge-v1, SCN against MLP. " + STATS,
             (r) => isDriving(r.env_id));
    },
    table3() {
      const box = document.getElementById("view-table3");
      box.append(el("h2", {}, "Table 3: Atari games won, SCN-8 against MLP-512"));
      const t3 = D.tables.atari_table3, games = D.tables.atari_games;
      if (!t3) { box.append(el("p", { class: "note empty" }, "No Atari runs in this report."));
                 return; }
      box.append(table(plainColumns(t3), t3.rows, "table3-table"));
      if (games) box.append(el("h2", {}, "Per game"), table(plainColumns(games), games.rows,
                                                             "games-table"));
    },
    tables() {
      const box = document.getElementById("view-tables");
      box.append(el("p", { class: "note" }, "Every table of report.md (the CSV files beside " +
                    "it), sortable: click a header."));
      for (const [name, t] of Object.entries(D.tables)) {
        box.append(el("h2", {}, `${t.title} (${name}.csv, ${t.rows.length} rows)`),
                   table(plainColumns(t), t.rows, name + "-all"));
      }
    },
    runs() {
      const t = D.runs, idx = (c) => t.columns.indexOf(c);
      const link = (c) => (r) => r[idx(c)] ? el("a", { href: r[idx(c)] }, c) : "";
      const cols = plainColumns(t).map((c) => ["config", "summary"].includes(c.key) ?
        { ...c, cell: link(c.key), text: true } : c);
      document.getElementById("view-runs").append(
        el("h2", {}, `Runs (${t.rows.length})`),
        el("p", { class: "note" }, "Every run directory: its final, average and curve-average " +
           "reward, its wall time, and links to its config.json and summary.json."),
        table(cols, t.rows, "runs-table"));
    },
  };

  // -- start -------------------------------------------------------------------------------------
  vsRows.forEach((r) => r.task = D.tasks[r.env_id] || r.env_id);
  window.scnReport = { ready: false, charts: 0 };
  document.getElementById("title").textContent = D.title;
  document.getElementById("subtitle").textContent = `Runs directory: ${D.runs_dir}. ` +
    `${D.runs.rows.length} run(s). Beside this page: report.md, its CSV tables and PNG figures.`;
  const nav = document.getElementById("nav");
  for (const [v, label] of VIEWS) {
    nav.append(el("button", { id: "nav-" + v, on: { click: () => show(v) } }, label));
  }
  if (!algos.length) {
    document.getElementById("curve-charts").append(el("p", { class: "note" },
                                                      "No finished runs with episodes."));
    BUILD.curves = () => {};
  }
  const first = location.hash.slice(1);
  show(VIEWS.some(([v]) => v === first) ? first : "curves");
  window.scnReport.ready = true;
})();
