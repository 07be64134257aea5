"""The web page in headless Chromium against a real sim, daemon and `teachbot ui`: push-to-talk
through the browser's (fake) microphone, Figure 5 taught from the text box and run with the
highlighted vertex moving, the camera while the robot turns, the e-stop button, the task
library, and the page's errors (a daemon that goes away and comes back, a page server that
does, a refused microphone, a recording over the limit, an unknown task). Screenshots of the
teaching, running and camera views go to $TEACHBOT_ARTIFACTS (else pytest's tmp dir)."""

from __future__ import annotations

import json

import pytest

from daemon_fixtures import daemons, talk  # noqa: F401 - fixtures
from paper import COFFEE, GET_COFFEE
from paths import GOLDEN
from ui_fixtures import (artifacts, browsers, fixture_seconds, microphone_wav,  # noqa: F401
                         ui_processes)

TURN_LEFT = "clean/fig5_04__en-us_180.flac"  # "Turn left", a fixture of the Figure 5 set
TURN_LEFT_REPLY = "I will turn left for 90 degrees."
RUN_S = 240.0  # a generous wait for a whole run on a loaded machine


@pytest.fixture
def page(talk, ui_processes, browsers, tmp_path):
    """`sim, daemon, client, events, ui, browser = page(world=..., microphone=FIXTURE,
    camera=False, **talk keywords)`: the system with a browser on its page, once the page shows
    the assistant and the robot up. The camera is watched only by the tests that look at it
    (`?camera=off`): its frames cost the sim and the server CPU a loaded machine lacks."""
    def start(world="empty", speed=1, microphone=None, browser=None, camera=False, **kw):
        sim, daemon, client, events = talk(world=world, speed=speed, **kw)
        ui = ui_processes([daemon.endpoint, sim.endpoint])
        wav = microphone_wav(microphone, tmp_path) if microphone else None
        b = browsers(ui.url + ("" if camera else "?camera=off"), microphone=wav, **(browser or {}))
        b.wait(lambda: b.js("return document.body.dataset.assistant === 'up' && "
                            "document.body.dataset.robot === 'up'"), what="the assistant and the robot up")
        return sim, daemon, client, events, ui, b
    return start


def golden_replies(name: str) -> list[str]:
    return [turn["reply"] for turn in json.loads((GOLDEN / f"{name}.json").read_text())["turns"]]


def teach(browser, lines, replies=None) -> None:
    """Type each line into the text box and wait for its reply (the golden one, if given)."""
    for i, text in enumerate(lines):
        before = len(browser.replies())
        browser.type(text)
        expected = replies[i] if replies else ""
        browser.wait_reply(expected, after=before)


def test_push_to_talk_shows_the_transcript_the_reply_and_the_new_vertex(page):
    sim, daemon, client, events, ui, browser = page(microphone=TURN_LEFT)
    assert browser.vertices() == []
    hold_s = fixture_seconds(TURN_LEFT) + 1.0
    browser.hold("#ptt", hold_s)
    browser.wait_reply(TURN_LEFT_REPLY)
    heard = browser.text("#heard")
    assert "turn left" in heard.lower() and "confidence" in heard, heard
    assert any(kind == "heard" and "turn left" in text.lower() for kind, text in browser.conversation())
    browser.wait(lambda: browser.vertices() == ["v0"], what="the graph's first vertex")
    assert browser.current() == "v0"
    push = browser.measured()["pushes"][-1]
    # the recording is the browser's own rate, as long as the microphone was open (a loaded
    # machine opens it later and may drop blocks: its length is not asserted, its words are)
    assert push["rateHz"] >= 8000 and push["seconds"] > 0 and push["opened"] >= push["press"]
    assert push["transcript"].lower() == "turn left" and push["speechEnd"] is not None

    # the space bar is push-to-talk too (focus is on the button, not in a text field)
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    before = len(browser.replies())
    ActionChains(browser.driver).key_down(Keys.SPACE).pause(hold_s).key_up(Keys.SPACE).perform()
    browser.wait_reply(TURN_LEFT_REPLY, after=before)
    browser.wait(lambda: browser.vertices() == ["v0", "v1"], what="the graph's second vertex")
    assert browser.current() == "v1"
    assert events.of("heard")[-1].decoder  # the daemon heard it as audio, through its recognisers


def test_teach_figure_5_from_the_text_box_run_it_and_follow_the_highlighted_vertex(page):
    sim, daemon, client, events, ui, browser = page(world="get_coffee")
    teach(browser, GET_COFFEE, golden_replies("fig5_get_coffee"))
    assert browser.vertices() == [f"v{i}" for i in range(7)]
    browser.type("save as get coffee")
    browser.wait_reply("get coffee")
    browser.screenshot("teaching")

    browser.wait(lambda: "get coffee" in browser.js(
        "return [...document.querySelectorAll('#tasks button.task')].map(b => b.dataset.name);"),
        what="get coffee in the task library")
    browser.click('#tasks button.task[data-name="get coffee"]')
    browser.wait(lambda: browser.js("return !document.getElementById('task-view').hidden"),
                 what="the task's view")
    assert browser.js("return document.querySelectorAll('#task-picture svg g.node').length") >= 7
    runs_before = len(browser.measured()["currents"])
    browser.click("#task-run")

    browser.wait(lambda: browser.js("return document.getElementById('graph').dataset.source") == "run",
                 what="the run's graph")
    browser.wait(lambda: len(browser.visited()) >= 2, RUN_S, "two vertices visited")
    browser.screenshot("running")
    browser.wait(lambda: any(kind == "outcome" and "completed" in text
                             for kind, text in browser.conversation()), RUN_S, "the run completed")
    assert ("said", COFFEE) in browser.conversation()
    during = [c["id"] for c in browser.measured()["currents"][runs_before:] if c["source"] == "run"]
    moved = [v for i, v in enumerate(during) if v and (i == 0 or during[i - 1] != v)]
    assert len(set(moved)) >= 4, during  # the highlight went from vertex to vertex
    assert moved[0] == "v0", during
    assert events.wait("outcome").outcome == "completed"


def test_the_camera_changes_while_the_robot_turns(page):
    sim, daemon, client, events, ui, browser = page(world="get_coffee", camera=True)
    browser.wait(lambda: browser.measured()["frames"] >= 10, what="ten camera frames")
    browser.wait(lambda: "frames/s" in browser.text("#fps") and browser.measured()["fps"] > 0,
                 what="the frame rate shown")
    browser.wait(lambda: "θ" in browser.text("#pose"), what="the pose")
    before = browser.wait(browser.camera_frame, what="a camera frame")
    pose_before = browser.text("#pose")
    teach(browser, ["turn left", "stop", "run it"])
    browser.wait(lambda: "moving" in browser.text("#robot-state"), RUN_S, "the robot moving")
    browser.screenshot("camera")
    browser.wait(lambda: any(kind == "outcome" for kind, _ in browser.conversation()), RUN_S,
                 "the run's end")
    after = browser.wait(browser.camera_frame, what="a camera frame")
    assert after != before
    browser.wait(lambda: browser.text("#pose") != pose_before, what="the pose to change")
    theta = lambda text: int(text.split("θ ")[1].rstrip("°"))  # noqa: E731
    assert theta(browser.text("#pose")) > theta(pose_before), browser.text("#pose")  # turned left


def test_the_estop_button_stops_a_run_and_release_frees_it(page):
    sim, daemon, client, events, ui, browser = page()
    teach(browser, ["forward 10 meters", "stop", "run it"])
    browser.wait(lambda: "moving" in browser.text("#robot-state"), RUN_S, "the robot moving")
    browser.click("#estop")
    browser.wait(lambda: browser.element("#estop").get_attribute("aria-pressed") == "true",
                 what="the e-stop latched")
    outcome = events.wait("outcome", RUN_S)
    assert outcome.outcome == "stopped", outcome
    browser.wait(lambda: any(kind == "reply" and "e-stop" in text for kind, text in browser.conversation()),
                 what="the e-stop's reply")
    assert sim.state.estop
    truth = sim.settled_truth(30)
    assert truth.robot.x < 9.0  # stopped well before the 10 meters

    browser.click("#release")
    browser.wait(lambda: browser.element("#estop").get_attribute("aria-pressed") == "false",
                 what="the e-stop released")
    sim.wait_for(lambda: not sim.state.estop)
    # Escape latches it from the keyboard, wherever the focus is
    browser.element("#text").click()
    from selenium.webdriver.common.keys import Keys

    browser.element("#text").send_keys(Keys.ESCAPE)
    sim.wait_for(lambda: sim.state.estop, 30)
    browser.click("#release")
    sim.wait_for(lambda: not sim.state.estop, 30)


def test_the_task_library_shows_runs_corrects_renames_and_deletes(page):
    sim, daemon, client, events, ui, browser = page()
    teach(browser, ["forward 1 meter", "turn left", "save as hop"])
    button = '#tasks button.task[data-name="{}"]'
    browser.wait(lambda: browser.js("return !!document.querySelector(arguments[0])", button.format("hop")),
                 what="hop in the library")
    browser.click(button.format("hop"))
    browser.wait(lambda: browser.text("#task-name") == "hop", what="hop shown")
    assert browser.js("return document.querySelectorAll('#task-picture svg g.node[id^=v]').length") == 2
    assert browser.text("#task-description")

    rename = browser.element("#task-rename-to")
    rename.clear()
    rename.send_keys("jump")
    browser.click("#task-rename")
    browser.wait(lambda: browser.text("#task-name") == "jump", what="the renamed task shown")
    names = browser.js("return [...document.querySelectorAll('#tasks button.task')].map(b => b.dataset.name)")
    assert "jump" in names and "hop" not in names
    assert ui.get("/api/tasks")["tasks"] == ["jump"]

    browser.click("#task-run")
    browser.wait(lambda: any(kind == "outcome" and "completed" in text for kind, text in browser.conversation()),
                 RUN_S, "the run of jump completed")

    before = len(browser.replies())
    browser.click("#task-correct")
    browser.wait_reply("confirm", after=before, timeout_s=RUN_S)  # "Should I confirm this action or revert it?"
    teach(browser, ["stop"])
    events.wait("outcome", RUN_S, count=2)

    browser.click("#task-delete")
    assert "really delete" in browser.text("#task-delete")
    browser.click("#task-delete")
    browser.wait(lambda: not browser.js("return !!document.querySelector(arguments[0])", button.format("jump")),
                 what="jump gone from the library")
    assert ui.get("/api/tasks")["tasks"] == []


def test_an_unknown_task_is_an_error_in_the_page(page):
    sim, daemon, client, events, ui, browser = page()
    teach(browser, ["forward 1 meter", "save as hop"])
    button = '#tasks button.task[data-name="hop"]'
    browser.wait(lambda: browser.js("return !!document.querySelector(arguments[0])", button),
                 what="hop in the library")
    status, _ = ui.request("DELETE", "/api/tasks/hop")  # someone else deletes it
    assert status == 200
    browser.click(button)  # the page's list is older than that
    browser.wait(lambda: "hop" in browser.errors(), what="the unknown task's error")
    assert browser.js("return document.getElementById('task-view').hidden")


def test_the_page_reconnects_when_the_daemon_and_its_server_go_away_and_come_back(page):
    sim, daemon, client, events, ui, browser = page(camera=True)
    teach(browser, ["forward 1 meter"])
    daemon.kill()
    browser.wait(lambda: "not running" in browser.errors(), what="the daemon's absence shown")
    assert "down" in browser.text("#status")
    daemon.start()
    browser.wait(lambda: browser.js("return document.body.dataset.assistant === 'up'"),
                 what="the daemon back")
    browser.wait(lambda: "not running" not in browser.errors(), what="the error cleared")
    browser.wait(lambda: browser.vertices() == ["v0"], what="the resumed lesson's graph")
    teach(browser, ["turn left"], ["I will turn left for 90 degrees."])

    ui.stop()
    browser.wait(lambda: "does not answer" in browser.errors(), what="the server's absence shown")
    frames = browser.measured()["frames"]
    ui.start()
    browser.wait(lambda: "does not answer" not in browser.errors(), what="the page reconnected")
    browser.wait(lambda: browser.measured()["frames"] > frames + 5, what="the camera back")
    teach(browser, ["turn right"], ["I will turn right for 90 degrees."])
    browser.wait(lambda: len(browser.vertices()) == 3, what="the third vertex")


def test_a_refused_microphone_and_a_recording_over_the_limit_are_errors_in_the_page(page):
    sim, daemon, client, events, ui, browser = page(browser={"microphone_allowed": False})
    browser.hold("#ptt", 1.0)
    browser.wait(lambda: "microphone permission refused" in browser.errors(), what="the refusal shown")
    assert browser.vertices() == []

    reply = browser.driver.execute_async_script("""
        const done = arguments[arguments.length - 1];
        const big = new Blob([new Uint8Array(17 * 1024 * 1024)], {type: 'audio/wav'});
        window.teachbot.sendRecording(big).then(done, e => done(String(e)));""")
    assert reply is None
    assert "the recording is too big" in browser.errors(), browser.errors()
    teach(browser, ["forward 1 meter"], ["I will go forward for 1 meter"])  # nothing broke
    browser.wait(lambda: browser.vertices() == ["v0"], what="the typed step's vertex")
