/* m2 viewer: list pages reload themselves when the store's log grew (m2 mine writing). */
(function () {
  "use strict";
  const main = document.querySelector("main[data-last-seq]");
  let known = main ? main.dataset.lastSeq : null;
  setInterval(async () => {
    try {
      const r = await fetch("/api/version", {headers: {"Accept": "application/json"}});
      if (!r.ok) return;
      const v = String((await r.json()).last_seq);
      if (known === null) { known = v; return; }
      if (v !== known) location.reload();
    } catch (e) { /* server away for a moment */ }
  }, 3000);
})();
