/* m2 viewer: the tree page, for `m2 serve` and for `m2 view`'s self-contained file.
 *
 * Safety: everything this page shows comes from untrusted sources (model outputs, intents,
 * texts read off screens).  It is written with textContent / d3's .text() only, never as
 * HTML; URLs are built only from 64-hex content hashes (or data:image URIs embedded by
 * m2 view).
 *
 * The tree's state — at the latest event or at any point of the replay — always comes from
 * the reducer on the Python side: m2 serve folds the events up to the slider's position
 * (/api/trees/ID/state?version=V); m2 view's file carries, per event, the records of the
 * nodes the reducer changed, and this page only puts those records in place.
 */
(function () {
  "use strict";
  const page = document.getElementById("tree-page");
  if (!page) return;

  const HEX = /^[0-9a-f]{64}$/;
  const CARD_W = 206, CARD_H = 76, THUMB_W = 34, ROW = 92, COL = 256, TOOLBAR_H = 48;
  const VISIBLE_LIMIT = 160;     // a larger tree opens collapsed below this many nodes
  const THUMB_MIN_SCALE = 0.22;  // no thumbnails when zoomed out further than this
  const POLL_MS = 2000;

  // -- small DOM helpers (text only) -------------------------------------------------------
  function h(tag, attrs, ...kids) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === null || v === undefined || v === false) continue;
      if (k === "class") e.className = v;
      else if (k === "text") e.textContent = String(v);
      else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
      else e.setAttribute(k, String(v));
    }
    for (const kid of kids) {
      if (kid === null || kid === undefined || kid === false) continue;
      e.append(kid instanceof Node ? kid : String(kid));
    }
    return e;
  }
  const SVGNS = "http://www.w3.org/2000/svg";
  function s(tag, attrs) {
    const e = document.createElementNS(SVGNS, tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "text") e.textContent = String(v); else e.setAttribute(k, String(v));
    }
    return e;
  }
  const fmt = (v, d = 3) => (v === null || v === undefined ? "–" : Number(v).toFixed(d));
  const json = v => (v === null || v === undefined ? "–" : JSON.stringify(v));
  const cut = (t, n) => (t.length > n ? t.slice(0, n - 1) + "…" : t);
  function isImageURL(u) { return typeof u === "string" && (u.startsWith("data:image/") || u.startsWith("/")); }

  function actionLabel(a) {
    if (!a) return "–";
    switch (a.action) {
      case "click": case "long_press": return `${a.action} (${(a.coordinate || []).join(", ")})`;
      case "swipe": return `swipe (${(a.coordinate || []).join(", ")}) → (${(a.coordinate2 || []).join(", ")})`;
      case "type": case "key": case "open": return `${a.action} "${a.text}"`;
      case "system_button": return `press ${a.button}`;
      case "wait": return `wait ${a.time} s`;
      case "terminate": return `terminate ${a.status}`;
      default: return json(a);
    }
  }

  // -- where the data comes from ---------------------------------------------------------
  async function getJSON(url) {
    const r = await fetch(url, {credentials: "same-origin", mode: "cors"});  // as the page's preload asked
    if (!r.ok) {
      let msg = `${r.status}`;
      try { msg = (await r.json()).error || msg; } catch (e) { /* not JSON */ }
      throw new Error(msg);
    }
    return r.json();
  }

  function serveSource() {
    const api = page.dataset.api, base = page.dataset.blobs || "/";
    const details = new Map();
    return {
      live: true,
      tree: () => getJSON(api),
      stateAt: v => getJSON(`${api}/state?version=${v}`),
      node: async id => {
        if (!details.has(id)) details.set(id, await getJSON(`${api}/nodes/${id}`));
        return details.get(id);
      },
      version: () => getJSON(`${api}/version`),
      cost: () => getJSON(`${api}/cost`),
      forget: () => details.clear(),
      thumb: hash => (HEX.test(hash || "") ? `${base}thumbs/${hash}` : null),
      image: hash => (HEX.test(hash || "") ? `${base}blobs/${hash}` : null),
      fullLink: true,
    };
  }

  function fileSource(data) {
    // records replaced frame by frame: the reducer's output, never recomputed here
    let at = {v: 0, nodes: new Map(), tree: {}, marks: null};
    function replay(v) {
      if (v < at.v) at = {v: 0, nodes: new Map(), tree: {}, marks: null};
      for (let i = at.v; i < v; i++) {
        const f = data.frames[i];
        for (const r of f.nodes) at.nodes.set(r.id, r);
        at.tree = f.tree;
        if (f.marks) at.marks = f.marks;
        at.v = i + 1;
      }
      const f = data.frames[v - 1];
      return {tree: Object.assign({}, data.final.tree, at.tree), marks: at.marks,
              nodes: Array.from(at.nodes.values()),
              event: {seq: f.seq, version: f.version, type: f.type, summary: f.summary, touched: f.touched},
              cost: data.final.cost};
    }
    const img = (hash, kind) => {
      const u = ((data.images || {})[hash] || {})[kind];
      return typeof u === "string" && u.startsWith("data:image/") ? u : null;
    };
    return {
      live: false,
      tree: async () => data.final,
      stateAt: async v => replay(v),
      node: async id => (data.details || {})[id] || null,
      cost: async () => data.final.cost,
      thumb: hash => img(hash, "thumb"),
      image: hash => img(hash, "full"),
      fullLink: false,
    };
  }

  const embedded = document.getElementById("m2-data");
  const source = embedded ? fileSource(JSON.parse(embedded.textContent)) : serveSource();

  // -- page state ----------------------------------------------------------------------------
  const view = {
    records: new Map(), marks: {success: new Set(), recycled: new Set(), best: new Set()},
    tree: {}, cost: null, touched: new Set(), latest: 0, version: 0, selected: null,
    collapsed: new Set(), sizes: new Map(), autoCollapsed: false,
  };

  // a whole tree may come as one list per field (m2 serve's wire format for large trees)
  function nodeRecords(c) {
    if (Array.isArray(c)) return c;
    const n = c.id.length, out = new Array(n);
    for (let i = 0; i < n; i++) {  // one object literal: one shape for all records (fast in V8)
      out[i] = {id: c.id[i], parent: c.parent[i], depth: c.depth[i], children: c.children[i], action: c.action[i],
        description: c.description[i], rank: c.rank[i], prior: c.prior[i], candidate: c.candidate[i],
        expanded: c.expanded[i], ok: c.ok[i], status: c.status[i], reward: c.reward[i], q: c.q[i], n: c.n[i],
        proposed: c.proposed[i], valid_proposed: c.valid_proposed[i], shot: c.shot[i], width: c.width[i],
        height: c.height[i], app: c.app[i], recycle_stage: c.recycle_stage[i], recycled_intent: c.recycled_intent[i]};
    }
    return out;
  }

  function setState(payload) {
    view.records = new Map(nodeRecords(payload.nodes).map(r => [r.id, r]));
    const m = payload.marks || {};
    view.marks = {success: new Set(m.success_path || []), recycled: new Set(m.recycled_path || []),
                  best: new Set(m.best_path || [])};
    view.tree = payload.tree || {};
    if (payload.cost) view.cost = payload.cost;
    view.touched = new Set((payload.event && payload.event.touched) || []);
    view.event = payload.event || null;
    view.version = view.tree.version || 0;
    view.sizes = subtreeSizes();
  }

  function subtreeSizes() {
    const sizes = new Map(), order = [], stack = [0];
    while (stack.length) {
      const id = stack.pop(), r = view.records.get(id);
      if (!r) continue;
      order.push(id);
      for (const c of r.children) stack.push(c);
    }
    for (let i = order.length - 1; i >= 0; i--) {
      const r = view.records.get(order[i]);
      let n = 1;
      for (const c of r.children) n += sizes.get(c) || 0;
      sizes.set(order[i], n);
    }
    return sizes;
  }

  // A large tree opens with the best path open and then breadth-first, nodes on success and
  // recycled paths first at each depth, until about VISIBLE_LIMIT nodes show; the rest is
  // collapsed (a click on +N opens it).
  function autoCollapse() {
    view.collapsed.clear();
    if (view.records.size <= VISIBLE_LIMIT) return;
    const open = new Set(view.marks.best);
    let shown = 1;
    for (const id of open) shown += (view.records.get(id) || {children: []}).children.length;
    const marked = id => view.marks.success.has(id) || view.marks.recycled.has(id);
    let level = [0];
    while (level.length) {
      level.sort((a, b) => marked(b) - marked(a) || a - b);
      const next = [];
      for (const id of level) {
        const r = view.records.get(id);
        if (!r || !r.children.length) continue;
        if (!open.has(id)) {
          if (shown + r.children.length > VISIBLE_LIMIT) continue;
          open.add(id);
          shown += r.children.length;
        }
        for (const c of r.children) next.push(c);
      }
      level = next;
    }
    for (const r of view.records.values()) if (r.children.length && !open.has(r.id)) view.collapsed.add(r.id);
  }

  // -- drawing the tree ----------------------------------------------------------------------
  const svg = d3.select("#tree-svg");
  const gRoot = svg.append("g");
  const gLinks = gRoot.append("g").attr("class", "links");
  const gNodes = gRoot.append("g").attr("class", "nodes");
  let thumbTimer = null;
  const zoom = d3.zoom().scaleExtent([0.02, 2.5]).on("zoom", e => {
    gRoot.attr("transform", e.transform);
    clearTimeout(thumbTimer);
    thumbTimer = setTimeout(loadThumbs, 120);
  });
  svg.call(zoom).on("dblclick.zoom", null);

  function nodeClass(r) {
    const st = !r.expanded ? "pending" : (r.ok === false ? "failure" : (r.status || "intermediate"));
    const c = ["node", `st-${st}`];
    if (view.marks.success.has(r.id)) c.push("on-success");
    if (view.marks.recycled.has(r.id)) c.push("on-recycled");
    if (view.marks.best.has(r.id)) c.push("on-best");
    if (r.recycled_intent) c.push("recycled-end");
    if (view.version < view.latest && view.touched.has(r.id)) c.push("touched");  // replaying
    if (view.selected === r.id) c.push("selected");
    return c.join(" ");
  }

  function linkClass(id) {
    const c = ["link"];
    if (view.marks.success.has(id)) c.push("on-success");
    else if (view.marks.recycled.has(id)) c.push("on-recycled");
    if (view.marks.best.has(id)) c.push("on-best");
    const r = view.records.get(id);
    if (r && !r.expanded) c.push("pending");
    return c.join(" ");
  }

  function cardLines(r) {
    const what = r.id === 0 ? "root" : (r.description || actionLabel(r.action));
    const l2 = r.id === 0 ? cut(r.app || "", 26) : `rank ${r.rank} · v₀ ${fmt(r.prior, 2)}`;
    const l3 = `Q ${fmt(r.q)} · N ${r.n}`;
    let l4 = !r.expanded ? "not executed" : (r.ok === false ? "device failed" : (r.status || "–"));
    if (r.reward !== null && r.reward !== undefined) l4 += ` · r ${fmt(r.reward, 2)}`;
    return [cut(`#${r.id} ${what}`, 27), l2, l3, l4];
  }

  function layout() {
    const root = view.records.get(0);
    const hier = d3.hierarchy(root, r => (view.collapsed.has(r.id) ? null
      : r.children.map(id => view.records.get(id)).filter(Boolean)));
    d3.tree().nodeSize([ROW, COL]).separation((a, b) => (a.parent === b.parent ? 1 : 1.12))(hier);
    return hier;
  }

  function render() {
    if (!view.records.has(0)) return;
    const hier = layout();
    const nodes = hier.descendants(), links = hier.links();
    gLinks.selectAll("path").data(links, d => d.target.data.id).join("path")
      .attr("class", d => linkClass(d.target.data.id))
      .attr("d", d => {
        const x0 = d.source.y + CARD_W, y0 = d.source.x, x1 = d.target.y, y1 = d.target.x, mx = (x0 + x1) / 2;
        return `M${x0},${y0}C${mx},${y0} ${mx},${y1} ${x1},${y1}`;
      });
    const sel = gNodes.selectAll("g.node").data(nodes, d => d.data.id).join(enter => {
      const g = enter.append("g");
      g.append("rect").attr("class", "card").attr("width", CARD_W).attr("height", CARD_H).attr("rx", 7);
      g.append("image").attr("class", "thumb").attr("x", 5).attr("y", 5).attr("width", THUMB_W)
        .attr("height", CARD_H - 10).attr("preserveAspectRatio", "xMidYMid slice");
      for (let i = 0; i < 4; i++) g.append("text").attr("class", `l${i + 1}`).attr("x", THUMB_W + 12).attr("y", 17 + i * 15);
      g.on("click", (ev, d) => { ev.stopPropagation(); select(d.data.id); });
      g.on("mouseenter", function (ev, d) {  // the full label, made when first wanted
        const r = d.data, t = d3.select(this).selectAll("title").data([0]).join("title");
        t.text(`#${r.id} ${r.id === 0 ? "root" : (r.description || actionLabel(r.action))}` +
               (r.recycled_intent ? `\nrecycled intent: ${r.recycled_intent}` : ""));
      });
      return g;
    });
    sel.attr("class", d => nodeClass(d.data))
      .attr("data-node-id", d => d.data.id)
      .attr("transform", d => `translate(${d.y},${d.x - CARD_H / 2})`);
    sel.each(function (d) {
      const r = d.data, g = d3.select(this), lines = cardLines(r);
      for (let i = 0; i < 4; i++) g.select(`text.l${i + 1}`).text(lines[i]);
      // the recycled tag and the collapse toggle exist only on the nodes that need them
      g.selectAll("g.recycled-tag").data(r.recycled_intent ? [0] : []).join(enter => {
        const tag = enter.append("g").attr("class", "recycled-tag").attr("transform", `translate(${CARD_W - 62},-7)`);
        tag.append("rect").attr("width", 56).attr("height", 14).attr("rx", 7);
        tag.append("text").attr("x", 28).attr("y", 10.5).attr("text-anchor", "middle").text("recycled");
        return tag;
      });
      const closed = view.collapsed.has(r.id);
      g.selectAll("g.toggle").data(r.children.length ? [0] : []).join(enter => {
        const t = enter.append("g").attr("class", "toggle").attr("transform", `translate(${CARD_W},${CARD_H / 2})`);
        t.append("circle").attr("r", 10);
        t.append("text").attr("text-anchor", "middle").attr("dy", "0.35em");
        t.on("click", (ev) => { ev.stopPropagation(); toggle(d3.select(ev.currentTarget.parentNode).datum().data.id); });
        return t;
      }).classed("closed", closed).select("text").text(closed ? `+${(view.sizes.get(r.id) || 1) - 1}` : "−");
      const img = g.select("image.thumb");
      if (!r.shot && img.attr("href")) img.attr("href", null);
      if (r.shot && img.attr("data-shot") !== r.shot) img.attr("href", null).attr("data-shot", r.shot);
    });
    loadThumbs();
    renderSummary();
  }

  // only the cards on screen get their thumbnail, and only when they are big enough to see
  function loadThumbs() {
    const t = d3.zoomTransform(svg.node());
    if (t.k < THUMB_MIN_SCALE) return;
    const box = svg.node().getBoundingClientRect();
    let budget = 400;
    gNodes.selectAll("g.node").each(function (d) {
      if (budget <= 0) return;
      const r = d.data;
      if (!r.shot) return;
      const x = t.applyX(d.y), y = t.applyY(d.x);
      if (x < -CARD_W * t.k || x > box.width || y < -CARD_H * t.k || y > box.height + CARD_H * t.k) return;
      const img = d3.select(this).select("image.thumb");
      if (img.attr("href")) return;
      const url = source.thumb(r.shot);
      if (url && isImageURL(url)) { img.attr("href", url); budget--; }
    });
  }

  function bounds() {
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    gNodes.selectAll("g.node").each(d => {
      x0 = Math.min(x0, d.y); x1 = Math.max(x1, d.y + CARD_W + 14);
      y0 = Math.min(y0, d.x - CARD_H / 2); y1 = Math.max(y1, d.x + CARD_H / 2);
    });
    return {x0, x1, y0, y1};
  }

  function fit(animate) {
    const box = svg.node().getBoundingClientRect(), b = bounds();
    if (!isFinite(b.x0)) return;
    const free = box.height - TOOLBAR_H;  // the toolbar floats over the top of the canvas
    let k = Math.min(box.width / (b.x1 - b.x0 + 60), free / (b.y1 - b.y0 + 40), 1.1);
    let tx = (box.width - (b.x1 - b.x0) * k) / 2 - b.x0 * k;
    let ty = TOOLBAR_H + (free - (b.y1 - b.y0) * k) / 2 - b.y0 * k;
    if (k < 0.35) {  // too small to read: start at the root, readable
      const root = gNodes.select('g.node[data-node-id="0"]').datum();
      k = 0.7; tx = 30; ty = TOOLBAR_H + free / 2 - root.x * k;
    }
    const t = d3.zoomIdentity.translate(tx, ty).scale(k);
    (animate ? svg.transition().duration(300) : svg).call(zoom.transform, t);
  }

  function toggle(id) {
    if (view.collapsed.has(id)) view.collapsed.delete(id); else view.collapsed.add(id);
    render();
  }

  // -- summary ------------------------------------------------------------------------------
  function chip(label, value, cls) {
    return h("span", {class: `chip ${cls || ""}`}, h("span", {class: "k", text: label}), h("span", {class: "v", text: value}));
  }

  function renderSummary() {
    const t = view.tree, task = t.task || {}, cfg = t.config || {};
    document.getElementById("intent").textContent = t.intent || "";
    const facts = document.getElementById("tree-facts");
    const outcome = t.finished ? t.outcome : "running";
    const items = [
      chip("tree", t.tree_id || page.dataset.treeId, "mono"),
      chip("task", task.task_id || "–", "mono"),
      chip("app", task.app || "–"),
      chip("variant", cfg.variant || "–"),
      chip("outcome", outcome, `outcome-${outcome}`),
      chip("nodes", String(t.nodes)),
      chip("iterations", String(t.iterations)),
      chip("model calls", String(t.model_calls)),
      chip("successes", String((t.successes || []).length)),
      chip("recycled", String(t.recycled || 0)),
    ];
    if (t.error) {
      items.push(chip("error", `${t.error.kind || "error"}: ${t.error.message || ""} (${t.error.where || "?"})`, "outcome-errored"));
    }
    const c = view.cost;
    if (c && c.total) {
      const unpriced = c.total.unpriced_calls && !c.total.money;
      items.push(chip("cost", unpriced ? "no prices" : fmt(c.total.money, 4), "money"));
      items.push(chip("device s", fmt(c.total.device_s, 1)));
      if (c.trajectories && !unpriced) items.push(chip("per trajectory", fmt(c.total.money / c.trajectories, 4), "money"));
    }
    facts.replaceChildren(...items);
  }

  // -- the node panel ------------------------------------------------------------------------
  const panel = document.getElementById("panel");

  function overlayAction(layer, a, w, hgt, cls) {
    if (!a) return;
    const r = Math.max(w, hgt) * 0.022;
    const [x, y] = a.coordinate || [null, null];
    if ((a.action === "click" || a.action === "long_press") && x !== null) {
      layer.append(s("circle", {cx: x, cy: y, r: r * 1.6, class: `tap ${cls}`}));
      layer.append(s("circle", {cx: x, cy: y, r: r * 0.45, class: `tap-dot ${cls}`}));
      if (a.action === "long_press") layer.append(s("circle", {cx: x, cy: y, r: r * 2.5, class: `tap ${cls}`}));
    } else if (a.action === "swipe" && x !== null && a.coordinate2) {
      const [x2, y2] = a.coordinate2;
      layer.append(s("line", {x1: x, y1: y, x2: x2, y2: y2, class: `swipe ${cls}`, "marker-end": "url(#m2-arrow-p)"}));
      layer.append(s("circle", {cx: x, cy: y, r: r * 0.7, class: `tap-dot ${cls}`}));
    }
    if (!["click", "long_press", "swipe"].includes(a.action) && cls !== "cand") {
      const fs = w * 0.045, label = actionLabel(a);
      const g = s("g", {class: `banner ${cls}`});
      g.append(s("rect", {x: w * 0.05, y: hgt * 0.42, width: w * 0.9, height: fs * 2.2, rx: fs * 0.4}));
      g.append(s("text", {x: w * 0.5, y: hgt * 0.42 + fs * 1.45, "text-anchor": "middle", "font-size": fs, text: cut(label, 40)}));
      layer.append(g);
    }
  }

  function screen(title, rec, actions) {
    const fig = h("figure", {class: "screen"});
    const url = rec && rec.shot ? source.image(rec.shot) : null;
    if (!url || !isImageURL(url)) {
      fig.append(h("div", {class: "noshot", text: "no screenshot"}), h("figcaption", {text: title}));
      return fig;
    }
    const w = rec.width || 1080, hgt = rec.height || 2400;
    const holder = h("div", {class: "shot"});
    const img = h("img", {src: url, alt: title, class: "shot-img"});
    const layer = s("svg", {viewBox: `0 0 ${w} ${hgt}`, class: "overlay", preserveAspectRatio: "none"});
    const d = s("defs");
    const mk = s("marker", {id: "m2-arrow-p", viewBox: "0 0 10 10", refX: 8, refY: 5, markerWidth: 4, markerHeight: 4, orient: "auto-start-reverse"});
    mk.append(s("path", {d: "M 0 0 L 10 5 L 0 10 z", class: "arrow-head"}));
    d.append(mk);
    layer.append(d);
    for (const [a, cls, label] of actions) {
      overlayAction(layer, a, w, hgt, cls);
      if (label !== undefined && a && a.coordinate) {
        layer.append(s("text", {x: a.coordinate[0] + w * 0.03, y: a.coordinate[1] - w * 0.03, class: `mark-label ${cls}`,
                                "font-size": w * 0.04, text: label}));
      }
    }
    holder.append(img, layer);
    holder.addEventListener("click", () => fig.classList.toggle("zoomed"));
    const cap = h("figcaption", {text: title});
    if (source.fullLink) cap.append(" · ", h("a", {href: url, target: "_blank", rel: "noopener noreferrer", text: "full size"}));
    fig.append(holder, cap);
    return fig;
  }

  function kv(rows) {
    const t = h("table", {class: "kv"});
    for (const [k, v] of rows) t.append(h("tr", {}, h("th", {text: k}), h("td", {text: v === null || v === undefined ? "–" : String(v)})));
    return t;
  }
  const pre = (text, cls) => h("pre", {class: `raw ${cls || ""}`, text: text || ""});
  function usageText(u) {
    if (!u) return "–";
    return `${u.calls} call(s), ${u.prompt_tokens}+${u.completion_tokens} tokens, ${fmt(u.latency_s, 3)} s`;
  }

  function candidatesSection(d) {
    const cands = d.proposed || [];
    const sec = h("details", {class: "section candidates", open: ""}, h("summary", {text: `Candidates proposed here (${cands.length})`}));
    const byCand = new Map((d.children || []).map(c => [c.candidate, c]));
    const mergedInto = new Map();
    for (const g of (d.merged && d.merged.groups) || []) for (const i of g.slice(1)) mergedInto.set(i, g[0]);
    for (const c of cands) {
      const child = byCand.get(c.index);
      let fate = "not kept";
      if (!c.action) fate = "invalid";
      else if (child) fate = `→ node #${child.node_id}, rank ${child.rank}, v₀ ${fmt(child.prior, 2)}`;
      else if (mergedInto.has(c.index)) fate = `merged into candidate ${mergedInto.get(c.index)}`;
      const box = h("div", {class: `candidate ${c.action ? "valid" : "invalid"}`, "data-candidate": c.index},
        h("div", {class: "cand-head"}, h("b", {text: `#${c.index}`}), " ", h("span", {class: "mono", text: c.backend}),
          " ", h("span", {class: "fate", text: fate})),
        kv([["description", c.description], ["action", c.action ? actionLabel(c.action) : "–"],
            ["error", c.error], ["thought", c.thought], ["usage", usageText(c.usage)]]),
        h("div", {class: "raw-label", text: "raw output"}), pre(c.raw));
      if (child) {
        box.classList.add("kept");
        box.addEventListener("dblclick", () => select(child.node_id));
      }
      sec.append(box);
    }
    return sec;
  }

  function orchestraSection(d) {
    if (!d.merged && !d.ranked) return null;
    const sec = h("details", {class: "section orchestra"}, h("summary", {text: "OrchestraAgent: merging and ranking"}));
    if (d.merged) {
      sec.append(h("h4", {text: "merge groups (the first of each is kept)"}),
        h("p", {class: "mono", text: d.merged.groups.map(g => `[${g.join(", ")}]`).join("  ")}),
        h("div", {class: "raw-label", text: `raw answer · ${usageText(d.merged.usage)}`}), pre(d.merged.raw));
    }
    if (d.ranked) {
      sec.append(h("h4", {text: `ranking: ${d.ranked.order.join(" > ")}`}));
      d.ranked.queries.forEach((q, i) => {
        sec.append(h("div", {class: "query"},
          h("div", {text: `query ${i + 1}: options [${q.options.join(", ")}] → chose ${q.choice} · ${usageText(q.usage)}`}),
          pre(q.raw)));
      });
    }
    return sec;
  }

  function judgeSection(d) {
    if (!d.judged.length && !d.rollouts.length) return null;
    const sec = h("details", {class: "section judge", open: ""}, h("summary", {text: "JudgeAgent"}));
    for (const j of d.judged) {
      sec.append(h("div", {class: `judgment st-${j.status}`}, h("b", {text: `${j.status}, reward ${fmt(j.reward)}`})));
      if (j.outcome) {
        sec.append(h("h4", {text: "outcome model"}),
          kv([["status", j.outcome.status], ["rationale", j.outcome.rationale], ["backend", j.outcome.backend],
              ["usage", usageText(j.outcome.usage)]]), pre(j.outcome.raw));
      }
      if (j.process) {
        sec.append(h("h4", {text: "process model"}),
          kv([["logit valid / invalid", `${fmt(j.process.logit_valid)} / ${fmt(j.process.logit_invalid)}`],
              ["reward", fmt(j.process.reward)], ["rationale", j.process.rationale], ["backend", j.process.backend],
              ["usage", usageText(j.process.usage)]]), pre(j.process.raw));
      }
    }
    for (const ro of d.rollouts) {
      sec.append(h("h4", {text: `rollout: ${ro.status}, reward ${fmt(ro.reward)}, ${ro.steps.length} steps`}));
      for (const st of ro.steps) sec.append(h("div", {class: "mono small", text: `${st.description || ""} ${json(st.action)}`}));
    }
    return sec;
  }

  function otherSection(d) {
    const parts = [];
    if (d.expanded) {
      const c = d.expanded.cost || {};
      parts.push(h("h4", {text: "executed"}), kv([["action", actionLabel(d.expanded.action)], ["ok", d.expanded.ok],
        ["error", d.expanded.error],
        ["cost", `${c.steps || 0} steps, ${c.restores || 0} restores, ${c.replayed_steps || 0} replayed, ${fmt(c.device_s, 2)} device s`]]));
    }
    for (const f of d.env_failures) parts.push(h("div", {class: "env-failure", text: `environment error (attempt ${f.attempt}${f.will_retry ? ", retried" : ""}): ${f.error}`}));
    for (const o of d.other) parts.push(h("h4", {text: o.title}), kv(o.rows));  // prepared by the server
    if (d.cost) {
      parts.push(h("h4", {text: "cost at this node"}), kv([["model calls", d.cost.calls],
        ["tokens", `${d.cost.prompt_tokens} + ${d.cost.completion_tokens}`], ["model latency s", fmt(d.cost.latency_s, 3)],
        ["device s", fmt(d.cost.device_s, 2)], ["money", fmt(d.cost.money, 5)]]));
    }
    if (!parts.length) return null;
    return h("details", {class: "section more", open: ""}, h("summary", {text: "Execution, recycling, cost"}), ...parts);
  }

  function pathCrumbs(id) {
    const path = [];
    for (let cur = view.records.get(id); cur; cur = view.records.get(cur.parent)) {
      path.unshift(cur.id);
      if (cur.parent === null || cur.parent === undefined) break;
    }
    const p = h("div", {class: "crumbs"});
    path.forEach((nid, i) => {
      if (i) p.append(" → ");
      p.append(h("a", {href: "#", text: `#${nid}`, onclick: ev => { ev.preventDefault(); select(nid); }}));
    });
    return p;
  }

  async function select(id) {
    view.selected = id;
    gNodes.selectAll("g.node").classed("selected", d => d.data.id === id);
    const r = view.records.get(id);
    if (!r) return;
    panel.replaceChildren(h("p", {class: "muted", text: `loading node #${id}…`}));
    let d;
    try {
      d = await source.node(id);
    } catch (err) {
      panel.replaceChildren(h("p", {class: "error", text: `node #${id}: ${err.message}`}));
      return;
    }
    if (view.selected !== id) return;
    d = d || {children: [], judged: [], rollouts: [], env_failures: [], other: [], proposed: []};
    const parent = r.parent === null || r.parent === undefined ? null : view.records.get(r.parent);
    const status = !r.expanded ? "not executed" : (r.ok === false ? "device failed" : r.status);
    const head = h("div", {class: "panel-head"},
      h("h2", {}, `Node #${id} `, h("span", {class: `badge st-${r.expanded ? r.status : "pending"}`, text: status})),
      pathCrumbs(id));
    const facts = kv([
      ["action", r.id === 0 ? "(root)" : actionLabel(r.action)], ["description", r.description],
      ["rank · initial value", r.rank === null ? "–" : `${r.rank} · ${fmt(r.prior, 3)}`],
      ["Q · N", `${fmt(r.q, 4)} · ${r.n}`], ["status · reward", `${status} · ${fmt(r.reward, 3)}`],
      ["depth", r.depth], ["app", r.app], ["candidates proposed (valid)", `${r.proposed} (${r.valid_proposed})`],
      ["recycling", r.recycle_stage ? `${r.recycle_stage}${r.recycled_intent ? ": " + r.recycled_intent : ""}` : null],
    ]);
    const screens = h("div", {class: "screens"});
    const proposed = (d.proposed || []).filter(c => c.action).map(c => [c.action, "cand", String(c.index)]);
    if (parent) screens.append(screen(`where the action was taken (node #${parent.id})`, parent, [[r.action, "act"]]));
    screens.append(screen(parent ? `after it (node #${id})` : "the start screen", r, proposed));
    const created = d.created ? h("p", {class: "small muted",
      text: `created from candidate ${d.created.candidate} of node #${d.created.parent} (rank ${d.created.rank}, initial value ${fmt(d.created.prior, 3)})`}) : null;
    const asOf = view.version < view.latest ? h("p", {class: "note", text: `as of event ${view.version} of ${view.latest} (replay)`}) : null;
    panel.replaceChildren(...[head, asOf, facts, created, screens, candidatesSection(d), orchestraSection(d),
                              judgeSection(d), otherSection(d)].filter(Boolean));
    panel.dataset.node = String(id);
    window.m2PanelAt = performance.now();
  }

  // -- replay ---------------------------------------------------------------------------------
  const slider = document.getElementById("slider"), label = document.getElementById("event-label");
  const playBtn = document.getElementById("play");
  let replayTimer = null, playing = null, pending = null, busy = false;

  function showEvent() {
    const e = view.event;
    label.textContent = e ? `event ${e.version} / ${view.latest} · seq ${e.seq} · ${e.type}: ${e.summary}`
      : `event ${view.version} / ${view.latest} (latest) · drag the slider to replay the search`;
  }

  async function goTo(v) {
    if (busy) { pending = v; return; }
    busy = true;
    try {
      const payload = v >= view.latest ? await source.tree() : await source.stateAt(v);
      setState(payload);
      if (v >= view.latest) view.latest = view.version;
      render();
      showEvent();
      page.dataset.version = String(view.version);
      if (view.selected !== null && view.records.has(view.selected)) select(view.selected);
    } catch (err) {
      label.textContent = `could not load event ${v}: ${err.message}`;
    } finally {
      busy = false;
    }
    if (pending !== null) { const p = pending; pending = null; goTo(p); }
  }

  slider.addEventListener("input", () => {
    clearTimeout(replayTimer);
    const v = Number(slider.value);
    label.textContent = `event ${v} / ${view.latest}…`;
    replayTimer = setTimeout(() => goTo(v), 80);
  });
  document.getElementById("latest").addEventListener("click", () => { stop(); slider.value = view.latest; goTo(view.latest); });
  function stop() { if (playing) { clearInterval(playing); playing = null; playBtn.textContent = "▶"; } }
  playBtn.addEventListener("click", () => {
    if (playing) { stop(); return; }
    if (Number(slider.value) >= view.latest) slider.value = 1;
    playBtn.textContent = "❚❚";
    playing = setInterval(() => {
      if (busy) return;
      const v = Number(slider.value) + 1;
      if (v > view.latest) { stop(); return; }
      slider.value = v;
      goTo(v);
    }, 300);
  });

  // -- toolbar ----------------------------------------------------------------------------------
  document.getElementById("fit").addEventListener("click", () => fit(true));
  document.getElementById("zoom-in").addEventListener("click", () => svg.transition().duration(200).call(zoom.scaleBy, 1.4));
  document.getElementById("zoom-out").addEventListener("click", () => svg.transition().duration(200).call(zoom.scaleBy, 1 / 1.4));
  document.getElementById("expand-all").addEventListener("click", () => { view.collapsed.clear(); render(); fit(true); });
  document.getElementById("collapse").addEventListener("click", () => {
    const keep = new Set([...view.marks.success, ...view.marks.best, ...view.marks.recycled]);
    view.collapsed = new Set([...view.records.values()].filter(r => r.children.length && !keep.has(r.id)).map(r => r.id));
    render(); fit(true);
  });

  // -- live: follow m2 mine while it writes ---------------------------------------------------
  async function poll() {
    try {
      const v = (await source.version()).version;
      if (v !== view.latest) {
        const following = Number(slider.value) >= view.latest;
        source.forget();
        view.latest = v;
        slider.max = String(v);
        if (following) { slider.value = String(v); await goTo(v); }
        source.cost().then(c => { view.cost = c; renderSummary(); }).catch(() => {});
        const ind = document.getElementById("live-indicator");
        if (ind) { ind.classList.add("pulse"); setTimeout(() => ind.classList.remove("pulse"), 800); }
      }
    } catch (err) { /* the server is gone or the tree is unreadable for a moment: try again */ }
  }

  // -- start ------------------------------------------------------------------------------------
  (async function start() {
    try {
      const payload = await source.tree();
      performance.mark("m2:data");
      setState(payload);
      performance.mark("m2:records");
      view.latest = view.version;
      slider.max = String(view.latest);
      slider.value = String(view.latest);
      autoCollapse();
      performance.mark("m2:state");
      render();
      performance.mark("m2:drawn");
      fit(false);
      showEvent();
      page.dataset.version = String(view.version);
      document.getElementById("loading").remove();
      if (view.tree.intent) document.title = `${view.tree.intent} · m2 viewer`;
      window.m2ReadyAt = performance.now();
      document.body.dataset.ready = "1";
      if (source.live) setInterval(poll, POLL_MS);
      source.cost().then(c => { view.cost = c; renderSummary(); }).catch(() => {});
    } catch (err) {
      document.getElementById("loading").textContent = `could not load the tree: ${err.message}`;
    }
  })();
})();
