"""web/seats.py and the dashboard's gate for a class: a seat's path and secret, the overview's table,
and the gate that lets a seat's browser in on its secret alone."""

from __future__ import annotations

from server.api.origin import AccessPolicy
from server.dashboard import dashboard_gate
from web.gate import HandshakeRequest
from web.seats import SeatRow, overview_html, rig_html, seat_path, seat_secret, viser_page

SECRET = "s3cret-of_seat-01"


def test_a_seat_path_carries_its_secret_and_nothing_else_does() -> None:
    assert seat_secret(seat_path(SECRET)) == SECRET
    assert seat_secret(seat_path(SECRET) + "/") == SECRET  # viser's page may add the slash
    assert seat_secret(seat_path("a/b")) == "a/b"  # quoted in the path, unquoted back
    for path in ("/", "/seat/", "/seat", "/seats/x", "/seat/a/b", "/index.html"):
        assert seat_secret(path) is None, path


def _row(seat_id: str, **kw: object) -> SeatRow:
    row: SeatRow = {"id": seat_id, "student": None, "state": "idle", "omega0_estimate": None,
                    "true_omega0": 15.0, "tracking_error": None, "secret": f"secret-{seat_id}"}
    return {**row, **kw}  # type: ignore[typeddict-item]


def test_the_overview_lists_every_seat_with_its_figures_and_link() -> None:
    table = overview_html([_row("seat-01", state="running", omega0_estimate=16.5, tracking_error=-0.0021,
                                student="<Ada>"),
                           _row("seat-02")])
    one = table.split('data-testid="overview-seat-01"')[1].split("</tr>")[0]
    two = table.split('data-testid="overview-seat-02"')[1].split("</tr>")[0]
    # 16.5 against 15.0 is +10.0 %; -0.0021 rad is -2.1 mrad
    assert "running" in one and "16.50" in one and "15.00" in one and "+10.0 %" in one and "-2.1 mrad" in one
    assert "&lt;Ada&gt;" in one and "<Ada>" not in table  # a student's name is text, never markup
    assert 'href="/seat/secret-seat-01"' in one and 'href="/seat/secret-seat-02"' in two
    assert "idle" in two and "–" in two  # no estimate yet: a dash, not a number
    assert 'data-testid="overview-rig"' not in table  # a class without a shared rig: no rig line


def test_the_overview_shows_the_rig_line_as_text_above_the_seats() -> None:
    table = overview_html([_row("seat-01")], rig="OUT OF SERVICE: no frames <from the bridge>; 1 waiting")
    rig = table.split('data-testid="overview-rig"')[1].split("</div>")[0]
    assert "OUT OF SERVICE: no frames &lt;from the bridge&gt;; 1 waiting" in rig  # escaped, never markup
    assert table.index("overview-rig") < table.index("overview-seat-01")
    assert rig_html(None) == "" and rig_html("") == ""  # a seat's view without a shared rig: nothing
    assert "your slot: 4:12 left &lt;b&gt;" in rig_html("your slot: 4:12 left <b>")


def _request(path: str, *, websocket: bool, cookie: str | None = None) -> HandshakeRequest:
    headers = {"host": ["127.0.0.1:8080"], "sec-fetch-mode": ["navigate"]}  # a browser's
    if cookie is not None:
        headers["cookie"] = [cookie]
    if websocket:
        headers["upgrade"] = ["websocket"]
    return HandshakeRequest(path=path, query="", headers=headers, websocket=websocket)


def test_the_gate_admits_a_seat_browser_on_its_secret_alone() -> None:
    policy = AccessPolicy(bind_host="127.0.0.1")
    gate = dashboard_gate(policy, is_seat_secret=lambda candidate: candidate == SECRET)
    page = gate(_request(seat_path(SECRET), websocket=False))
    assert page is not None and page.status == 200 and page.body == viser_page()  # viser's own page
    assert gate(_request(seat_path(SECRET), websocket=True)) is None  # its websocket: let through
    for wrong in (seat_path("not-the-secret"), "/seat/", seat_path(SECRET) + "/more"):
        for websocket in (False, True):
            answer = gate(_request(wrong, websocket=websocket))
            assert answer is not None and answer.status == 404, (wrong, websocket)
    # the ordinary arm's page and websocket still need the printed URL's session
    for websocket in (False, True):
        answer = gate(_request("/", websocket=websocket))
        assert answer is not None and answer.status == 403
    # without a class no seat path leads anywhere
    plain = dashboard_gate(policy)
    answer = plain(_request(seat_path(SECRET), websocket=True))
    assert answer is not None and answer.status == 404
