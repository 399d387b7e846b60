/* m2 viewer: each plot is drawn by the server (matplotlib); a plot without data says why, as text. */
(function () {
  "use strict";
  for (const fig of document.querySelectorAll("figure.plot")) {
    const img = fig.querySelector("img"), note = fig.querySelector(".plot-note");
    note.textContent = "drawing…";
    fetch(img.dataset.check, {headers: {"Accept": "application/json"}}).then(async r => {
      const body = await r.json();
      if (r.ok) { img.src = img.dataset.src; note.textContent = ""; }
      else { img.remove(); fig.classList.add("empty"); note.textContent = body.error || `error ${r.status}`; }
    }).catch(err => { note.textContent = String(err); });
  }
})();
