"""The console as a person uses it, in Debian's Chromium driven by Playwright, on a real fleet.

Open the page; see the robots on the map and the hierarchy tree; select a robot by clicking it
on the map; teach it a new two-state ``Approach`` by clicking and pressing keys; save; see the
new version running on every infantry robot; roll back in the library panel; correct the
controller's ``SquadControl``. Screenshots go to the test's tmp dir, and to
``$SWARM_CONSOLE_SHOTS`` (e.g. ``docs/console``) when that is set.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, expect, sync_playwright

from tests.console.conftest import ConsoleFleet, wait_for

pytestmark = pytest.mark.integration

TIMEOUT_MS = 20_000


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser: Browser, fleet: ConsoleFleet) -> Iterator[Page]:
    ctx = browser.new_context(viewport={"width": 1440, "height": 1000})
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.set_default_timeout(TIMEOUT_MS)
    expect.set_options(timeout=TIMEOUT_MS)
    pg.goto(fleet.url)
    yield pg
    ctx.close()
    assert not errors, errors  # no JavaScript error on the way


def _shot(pg: Page, tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    pg.screenshot(path=str(path), full_page=True)
    dest = os.environ.get("SWARM_CONSOLE_SHOTS")
    if dest:
        Path(dest).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(dest) / name)


def _row(pg: Page, rid: str) -> object:
    return pg.locator(f'#robots tbody tr[data-id="{rid}"]')


def _click_robot_on_map(pg: Page, rid: str) -> None:
    """Click where the map drew robot ``rid`` (the map's own hit list, in canvas pixels)."""
    pg.wait_for_function(
        "id => window.__console && window.__console.map.hits.some(h => h.id === id)", arg=rid
    )
    hit = pg.evaluate("id => window.__console.map.hits.find(h => h.id === id)", rid)
    canvas = pg.locator("#map")
    box = canvas.bounding_box()
    assert box is not None
    scale = box["width"] / pg.evaluate("document.getElementById('map').width")
    canvas.click(position={"x": hit["x"] * scale, "y": hit["y"] * scale})


def _wait_state(pg: Page, state: str) -> None:
    expect(pg.locator("#lesson-state")).to_have_text(f"state: {state}")


def _press(pg: Page, key: str, samples_after: int) -> None:
    pg.keyboard.press(key)
    expect(pg.locator("#sample-count")).to_have_text(str(samples_after))


def test_watch_teach_save_rollback_correct(page: Page, fleet: ConsoleFleet, tmp_path: Path) -> None:
    pg = page
    # -- watch: live connection, robots in the table, the map, the hierarchy tree
    expect(pg.locator("#conn")).to_have_text("live")
    expect(pg.locator("#robots tbody tr")).to_have_count(4)
    expect(_row(pg, "infantry-0").locator("td.c3")).to_contain_text("Approach")
    expect(pg.locator("#tree .ctrl[data-id='Squad@0']")).to_contain_text("SquadControl")
    expect(pg.locator("#tree .ctrl[data-id='Squad@0'] .feat")).to_contain_text("spot_far")
    expect(pg.locator("#tree li.agent")).to_have_count(4)
    expect(pg.locator("#map-info")).to_contain_text("21 robots")
    expect(pg.locator("#stats")).to_contain_text("4 live")
    frames0 = pg.evaluate("window.__consoleFrames")
    pg.wait_for_timeout(1000)
    assert pg.evaluate("window.__consoleFrames") - frames0 >= 5  # >= 5 updates a second
    _click_robot_on_map(pg, "infantry-0")
    expect(pg.locator("#selection")).to_contain_text("infantry-0")
    expect(_row(pg, "infantry-0")).to_have_class(re.compile("selected"))
    _shot(pg, tmp_path, "watch.png")

    # -- teach infantry-0 a new two-state Approach (go, hold) by clicking and pressing keys
    pg.click(".tab[data-tab=teach]")
    expect(pg.locator("#mode-new")).to_be_checked()
    pg.fill("#draft-name", "Approach")
    expect(pg.locator("#draft-states .state-name")).to_have_count(2)
    expect(pg.locator("#draft-features .feature-name")).to_have_value("DistanceTo")
    pg.click("#start-draft")
    expect(pg.locator("#lesson")).to_contain_text("teaching Approach on infantry-0")
    expect(_row(pg, "infantry-0").locator("td.c5")).to_contain_text("training:")
    pg.click("#lesson h2")  # focus off any input: keys go to the lesson
    pg.keyboard.press("1")
    _wait_state(pg, "go")
    _press(pg, "k", 3)
    _press(pg, "k", 4)
    pg.click("#state-buttons [data-state=hold]")  # a button does what its key does
    _wait_state(pg, "hold")
    _press(pg, "k", 7)
    _press(pg, "u", 6)  # undo the last keep
    _press(pg, "k", 7)
    rows = pg.locator("#samples tbody tr")
    expect(rows).to_have_count(7)
    expect(pg.locator("#samples thead")).to_contain_text("dist")
    first = rows.nth(0).locator("td")
    expect(first.nth(1)).to_have_text("start")
    expect(first.nth(2)).to_have_text("go")
    assert float(first.nth(3).inner_text()) > 0  # the feature value it recorded, by label
    _shot(pg, tmp_path, "teach.png")
    pg.keyboard.press("r")  # release: the draft runs on its own while we watch
    expect(pg.locator("#lesson .pill.released")).to_be_visible()
    expect(pg.locator("#state-buttons [data-state=go]")).to_be_disabled()
    pg.keyboard.press("t")  # take over: back in control from the state it is in
    expect(pg.locator("#lesson")).to_contain_text("you are in control")
    expect(pg.locator("#state-buttons [data-state=go]")).to_be_enabled()
    pg.keyboard.press("s")
    expect(pg.locator("#toast")).to_contain_text("saved Approach v2")
    pg.keyboard.press("Escape")  # stop: infantry-0 goes back to its controller
    expect(pg.locator("#lesson")).to_have_count(0)

    # -- the new version runs on every infantry robot
    for rid in ("infantry-0", "infantry-1"):
        expect(_row(pg, rid).locator("td.c4")).to_have_text("v2")
        expect(_row(pg, rid).locator("td.c5")).to_have_text("ok")
        expect(_row(pg, rid).locator("td.c6")).to_have_text("Squad@0")

    # -- library: roll back to v1 (it becomes v3 and reaches every agent)
    pg.click(".tab[data-tab=library]")
    item = pg.locator("#lib-list .lib-item[data-name=Approach]")
    expect(item).to_contain_text("latest v2")
    item.locator("tr[data-version='1'] button.rollback").click()
    expect(pg.locator("#toast")).to_contain_text("is now v3")
    expect(item).to_contain_text("latest v3")
    for rid in ("infantry-0", "infantry-1"):
        expect(_row(pg, rid).locator("td.c4")).to_have_text("v3")
    expect(pg.locator("#lib-controllers [data-controller='Squad@0']")).to_contain_text(
        "SquadControl"
    )
    _shot(pg, tmp_path, "library.png")

    # -- correct the controller's behavior: SquadControl, from the library
    pg.click(".tab[data-tab=hierarchy]")
    pg.click("#tree .ctrl[data-id='Squad@0']")
    expect(pg.locator("#selection")).to_contain_text("Squad@0")
    pg.click(".tab[data-tab=teach]")
    expect(pg.locator("#mode-library")).to_be_checked()
    expect(pg.locator("#lib-behavior")).to_have_value("SquadControl")
    pg.click("#start-library")
    expect(pg.locator("#lesson")).to_contain_text("teaching SquadControl on Squad@0")
    n0 = int(pg.locator("#sample-count").inner_text())
    pg.click("#lesson h2")
    pg.keyboard.press("2")  # regroup
    _wait_state(pg, "regroup")
    n1 = int(pg.locator("#sample-count").inner_text())
    assert n1 > n0
    _press(pg, "k", n1 + 1)
    pg.keyboard.press("1")  # search again
    _wait_state(pg, "search")
    _shot(pg, tmp_path, "teach-controller.png")
    pg.keyboard.press("s")
    expect(pg.locator("#toast")).to_contain_text("saved SquadControl v2")
    pg.keyboard.press("Escape")
    expect(pg.locator("#lesson")).to_have_count(0)
    lib = {b["name"]: b for b in fleet.get("/api/library")}
    assert lib["SquadControl"]["latest"] == 2 and lib["Approach"]["latest"] == 3
    ctrl = wait_for(
        lambda: (c := fleet.get("/api/controllers/Squad@0"))["stack"][0] == "SquadControl" and c,
        20,
        "Squad@0 back on SquadControl",
    )
    assert ctrl["stack"][0] == "SquadControl"
