//! The tap's live page (`qmp tap --http`) in a real headless browser,
//! Debian's chromium, while separate processes train reach: the success
//! curve and the per-actor table update, and refused metrics are shown.
//!
//! Without a browser on the machine the test says so and passes, unless
//! `QMP_REQUIRE_BROWSER=1` (as `.ci/run` sets, having installed chromium).
//! `QMP_TAP_SCREENSHOT=FILE` also saves a screenshot of the live page.

mod common;

use std::process::Command;
use std::time::Duration;

use common::*;

fn browser() -> Option<&'static str> {
    ["chromium", "chromium-browser", "google-chrome"].into_iter().find(|b| {
        Command::new(b)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// Chromium's headless flags for a container or CI machine (no sandbox, no GPU).
fn headless(browser: &str) -> Command {
    let mut c = Command::new(browser);
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--no-first-run",
        "--hide-scrollbars",
    ]);
    c
}

/// The page's DOM after its scripts have run for a few (virtual) seconds.
fn dom(browser: &str, url: &str) -> String {
    let out = headless(browser)
        .args(["--virtual-time-budget=8000", "--dump-dom", url])
        .output()
        .expect("run the browser");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The value of attribute `attr` on the element with id `id`.
fn attr(dom: &str, id: &str, attr: &str) -> Option<String> {
    let at = dom.find(&format!("id=\"{id}\""))?;
    let tag = &dom[dom[..at].rfind('<')?..at + dom[at..].find('>')?];
    let start = tag.find(&format!("{attr}=\""))? + attr.len() + 2;
    Some(tag[start..start + tag[start..].find('"')?].to_string())
}

/// The cells of actor `id`'s table row.
fn actor_row(dom: &str, id: &str) -> Option<Vec<String>> {
    let at = dom.find(&format!("data-actor=\"{id}\""))?;
    let row = &dom[at..at + dom[at..].find("</tr>")?];
    let cells = row.split("<td").skip(1);
    Some(
        cells
            .filter_map(|c| Some(c[c.find('>')? + 1..c.find("</td>")?].to_string()))
            .collect(),
    )
}

/// Episodes actor `id` has published, as its row says.
fn published(dom: &str, id: &str) -> u64 {
    let row = actor_row(dom, id).unwrap_or_default();
    row.get(4)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("actor {id}'s row: {row:?}"))
}

#[test]
fn the_page_shows_a_training_run_live_in_a_headless_browser() {
    let Some(browser) = browser() else {
        assert!(
            std::env::var("QMP_REQUIRE_BROWSER").as_deref() != Ok("1"),
            "QMP_REQUIRE_BROWSER=1 but no chromium: apt-get install chromium"
        );
        eprintln!("no chromium here: the page's browser test is skipped");
        return;
    };
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("tap-page");
    let net = Net::new("t-page");
    let run = dir.join("run");
    let (cfg, run_s) = (reach_qmp_config(&dir).display().to_string(), run.display().to_string());
    let fast = [
        "--set",
        "warmup_steps=1000",
        "--set",
        "test_episodes=10",
        "--set",
        "batches_per_episode=5",
    ];
    let mut args = vec![
        "reach", "--method", "qmp", "--config", &cfg, "--cycles", "12", "--out", &run_s,
    ];
    args.extend(fast);
    let mut learner = Role::spawn(&dir, "learner", &net.learner_args(&args));
    let mut server = Role::spawn(&dir, "server", &net.server_args());
    let mut a0 = Role::spawn(&dir, "a0", &net.actor_args("a0", 2));
    let mut a1 = Role::spawn(&dir, "a1", &net.actor_args("a1", 2));
    let addr = format!("127.0.0.1:{}", free_port());
    let mut tap = Role::spawn(&dir, "tap", &net.tap_args(&["--http", &addr, "--every", "60"]));
    assert!(
        wait_until(Duration::from_secs(20), || tap.stderr().contains("tap page")),
        "{}",
        tap.stderr()
    );

    // Metrics the tap must count and show, never choke on: not JSON, and
    // JSON without the fields an actor's row needs.
    use zenoh::Wait;
    let rogue = peer_session(&[&net.learner]);

    assert!(
        wait_until(Duration::from_secs(180), || cycles(&run) >= 2),
        "{}",
        learner.stderr()
    );
    let bad = format!("qmp/{}/metrics/actor/rogue", net.run);
    rogue.put(&bad, b"\xffnot json".to_vec()).wait().unwrap();
    rogue.put(&bad, r#"{"published": 1}"#).wait().unwrap();

    let url = format!("http://{addr}/?run={}", net.run);
    let first = dom(browser, &url);
    let points = |dom: &str| attr(dom, "success-chart", "data-points").and_then(|p| p.parse::<u64>().ok());
    let p1 = points(&first).unwrap_or_else(|| panic!("no success chart in the page:\n{first}"));
    assert!(p1 >= 1, "no cycle on the chart:\n{first}");
    assert!(first.contains("<svg"), "the chart is not drawn:\n{first}");
    for id in ["a0", "a1"] {
        assert!(actor_row(&first, id).is_some(), "no row for actor {id}:\n{first}");
    }
    assert!(
        first.contains("not a JSON object"),
        "not-JSON metrics are not shown:\n{first}"
    );
    assert!(
        first.contains("actor metrics without a number `env_steps_per_s`"),
        "metrics lacking fields are not shown:\n{first}"
    );
    assert!(
        first.contains(">reach<") && first.contains(">qmp<"),
        "task and method:\n{first}"
    );

    // Later, the same page shows more cycles and the actors' rows have moved on.
    assert!(
        wait_until(Duration::from_secs(180), || cycles(&run) >= p1 + 2),
        "{}",
        learner.stderr()
    );
    if let Ok(shot) = std::env::var("QMP_TAP_SCREENSHOT") {
        let out = headless(browser)
            .args([
                "--virtual-time-budget=8000",
                "--window-size=1300,1900",
                &format!("--screenshot={shot}"),
                &url,
            ])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let second = dom(browser, &url);
    let p2 = points(&second).unwrap();
    assert!(p2 > p1, "the success curve did not move: {p1} then {p2} points");
    for id in ["a0", "a1"] {
        let (before, after) = (published(&first, id), published(&second, id));
        assert!(
            after > before,
            "actor {id}'s row did not update: published {before} then {after}"
        );
    }

    for r in [&mut tap, &mut a0, &mut a1, &mut server, &mut learner] {
        r.kill();
    }
}
