"""The rig's part of a seat's page (``/seat/{id}?token=``): its place in the queue, then its countdown.

The page polls ``GET /api/rig/queue`` with the seat's secret every second (which keeps the seat in
contact: a page closed for longer than the grace gives its place up) and counts down between two
polls. It warns at the slot's two warnings (5 and 1 minutes; half and a tenth of a slot shorter
than 10 minutes), and has the queue's buttons: join, leave, start a run on the rig, and the rig's
e-stop.
"""

from __future__ import annotations

import json

POLL_MS = 1000  # the page's poll of GET /api/rig/queue: its contact with the queue (rig_queue.AWAY_S is 3 polls)

_SCRIPT = """<script>
(() => {
  const RIG = RIG_URL, START = START_URL, auth = {"Authorization": "Bearer " + SECRET};
  const $ = (id) => document.getElementById(id);
  let last = null, at = 0;
  const fmt = (s) => s >= 60 ? `${Math.floor(s / 60)} min ${Math.round(s % 60)} s` : `${s.toFixed(1)} s`;
  function render() {
    if (last === null) return;
    const q = last, out = q.rig.in_service ? "" : `The rig is out of service: ${q.rig.reason}. `;
    const held = q.holder ? `${q.holder.seat} holds the rig (${fmt(q.holder.ends_in_s)} left). ` : "";
    if (q.position === 0 && q.slot) {
      const left = Math.max(0, q.slot.ends_in_s - (performance.now() - at) / 1000);
      $("rig-status").textContent = out + "Your slot on the rig: start your run.";
      $("rig-countdown").textContent = `Your slot: ${fmt(left)} left`;
      const [first, lastWarning] = q.slot.warnings_s;
      const warning = left <= lastWarning ? lastWarning : left <= first ? first : null;
      $("rig-warning").textContent = warning === null ? "" : `Warning: less than ${fmt(warning)} of your slot left`;
    } else if (q.position) {
      $("rig-status").textContent = out + held +
        `You are number ${q.position} in the rig's queue; your turn in about ${fmt(q.wait_s)}.`;
      $("rig-countdown").textContent = "";
      $("rig-warning").textContent = "";
    } else {
      $("rig-status").textContent = out + held + "You are not in the rig's queue.";
      $("rig-countdown").textContent = "";
      $("rig-warning").textContent = "";
    }
    if (q.run) $("rig-run").textContent = `Your run on the rig: ${q.run.run_id} ${q.run.phase || ""}` +
      (q.run.omega0_estimate ? `, omega0 ${q.run.omega0_estimate.toFixed(3)} rad/s` : "");
  }
  async function poll() {
    try {
      const reply = await fetch(RIG + "/queue", {headers: auth});
      last = await reply.json(); at = performance.now(); render();
    } catch (error) { $("rig-status").textContent = "cannot reach the server: " + error; }
  }
  async function send(method, url, body) {
    const reply = await fetch(url, {method, headers: {...auth, "content-type": "application/json"},
                                    body: body === undefined ? undefined : JSON.stringify(body)});
    const answer = await reply.json();
    $("rig-reply").textContent = reply.ok ? (answer.run_id ? "started " + answer.run_id : "ok") :
      "refused: " + (Array.isArray(answer.detail) ? answer.detail.map((d) => d.msg).join("; ") : answer.detail);
    poll();
  }
  $("rig-join").onclick = () => send("POST", RIG + "/queue");
  $("rig-leave").onclick = () => send("DELETE", RIG + "/queue");
  $("rig-start").onclick = () => send("POST", START, {});
  $("rig-estop").onclick = () => send("POST", RIG + "/estop");
  setInterval(poll, POLL_MS);
  setInterval(render, 200);
  poll();
})();
</script>"""


def _js(value: str) -> str:
    """``value`` as a JavaScript string literal that cannot end the script element."""
    return json.dumps(value).replace("<", "\\u003c")


def rig_panel(base: str, token: str) -> str:
    """The rig's section of a seat's page, for the API at ``base`` and the seat's secret ``token``."""
    script = (_SCRIPT.replace("POLL_MS", str(POLL_MS)).replace("RIG_URL", _js(f"{base}/api/rig"))
              .replace("START_URL", _js(f"{base}/api/rig/run")).replace("SECRET", _js(token)))
    return ("<h2>The rig</h2><p>The class shares one real rig: join its queue, and start your run on it in your "
            "slot (the slot ends on time, your run with it).</p>"
            "<p id='rig-status' aria-live='polite'>...</p><p id='rig-countdown'></p>"
            "<p id='rig-warning' role='alert'></p><p id='rig-run'></p>"
            "<button id='rig-join' type='button'>Join the rig's queue</button> "
            "<button id='rig-leave' type='button'>Leave the queue</button> "
            "<button id='rig-start' type='button'>Start my run on the rig</button> "
            "<button id='rig-estop' type='button'>E-stop the rig</button>"
            f"<pre id='rig-reply' aria-live='polite'></pre>{script}")
