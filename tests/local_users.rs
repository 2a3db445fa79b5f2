//! Another user of the same machine against a group: its shared memory, its tools, its names
//! and its run folder (docs/SECURITY.md, "The machine's other users").
//!
//! The tests that need a second user create one (`useradd`) and remove it when they end; they
//! need root, which CI has. Without root they say so and check what one user can.

use cb_integration_tests::*;
use cb_shm_types::{sensor_flags, SensorState};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The name iceoryx2 gave a group's management segment before each run had a domain of its
/// own (`cb_<group>_` and the hash of the segment's name): what another user could plant.
fn old_predictable_segment(group: &str) -> PathBuf {
    PathBuf::from(format!(
        "/dev/shm/cb_{group}_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt"
    ))
}

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// A second, unprivileged user that the test creates and removes, with the workspace's
/// binaries linked into a folder it can reach (the clone's own folders may not be).
struct SecondUser {
    name: String,
    uid: u32,
    gid: u32,
    /// Holds `bin/` (the binaries) and `home/` (the user's own, 0700).
    dir: PathBuf,
}

impl SecondUser {
    /// A new user `cbt<pid><tag>`; `None` (and a line saying so) when this test is not root.
    fn create(tag: &str) -> Option<Self> {
        if !is_root() {
            eprintln!("skipped: creating a second user needs root (CI runs as root)");
            return None;
        }
        let name = format!("cbt{}{tag}", std::process::id());
        let _ = Command::new("userdel").arg(&name).output();
        let o = Command::new("useradd")
            .args(["--system", "--no-create-home", "--user-group"])
            .args(["--shell", "/usr/sbin/nologin", &name])
            .output()
            .expect("spawn useradd");
        assert!(
            o.status.success(),
            "useradd {name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let id = |flag: &str| -> u32 {
            let o = Command::new("id").args([flag, &name]).output().unwrap();
            String::from_utf8_lossy(&o.stdout).trim().parse().unwrap()
        };
        let (uid, gid) = (id("-u"), id("-g"));
        let dir = temp_dir(&format!("user{tag}"));
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        let bin_dir = dir.join("bin");
        std::fs::create_dir(&bin_dir).unwrap();
        std::fs::set_permissions(&bin_dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        for b in ["cb", "cb-echo", "cb-ticker"] {
            let to = bin_dir.join(b);
            if std::fs::hard_link(bin(b), &to).is_err() {
                std::fs::copy(bin(b), &to).unwrap();
            }
        }
        let home = dir.join("home");
        std::fs::create_dir(&home).unwrap();
        std::fs::set_permissions(&home, std::fs::Permissions::from_mode(0o700)).unwrap();
        let c = std::ffi::CString::new(home.to_str().unwrap()).unwrap();
        // SAFETY: chown of a folder this test just made.
        assert_eq!(unsafe { libc::chown(c.as_ptr(), uid, gid) }, 0);
        Some(Self {
            name,
            uid,
            gid,
            dir,
        })
    }

    /// `program args` run as this user, with `CB_STATE_DIR` in its own home.
    fn cmd(&self, program: &Path, args: &[&str]) -> Command {
        let mut c = Command::new("runuser");
        c.args(["-u", &self.name, "--", "env"])
            .arg(format!(
                "CB_STATE_DIR={}",
                self.home().join("state").display()
            ))
            .arg(program)
            .args(args)
            .current_dir(&self.dir);
        c
    }

    /// A shell command line run as this user.
    fn sh(&self, line: &str) -> std::process::Output {
        let o = Command::new("runuser")
            .args(["-u", &self.name, "--", "sh", "-c", line])
            .output()
            .expect("spawn runuser");
        eprintln!(
            "[{}] {line}: {} {}",
            self.name,
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        );
        o
    }

    fn home(&self) -> PathBuf {
        self.dir.join("home")
    }

    fn bin(&self, name: &str) -> PathBuf {
        self.dir.join("bin").join(name)
    }
}

impl Drop for SecondUser {
    fn drop(&mut self) {
        // Its processes first (a failed test may leave one), then the user and its files.
        let _ = Command::new("pkill")
            .args(["-KILL", "-u", &self.uid.to_string()])
            .output();
        let _ = Command::new("userdel").arg(&self.name).output();
        let _ = std::fs::remove_dir_all(&self.dir);
        let _ = self.gid;
    }
}

/// Waits for `child` at most `limit`; kills it and returns `None` if it is still running.
fn wait_at_most(
    child: &mut std::process::Child,
    limit: Duration,
) -> Option<std::process::ExitStatus> {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if let Ok(Some(st)) = child.try_wait() {
            return Some(st);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

/// A ping pair as group `group` with the given binaries, realtime, `duration` s, in `path`.
fn ping_file(path: &Path, group: &str, echo: &Path, ticker: &Path) {
    let mut lf = ping_group(group, "realtime", &[]);
    lf.duration_s = Some(3.0);
    lf.member_mut("echo").unwrap().binary = echo.display().to_string();
    lf.member_mut("ticker").unwrap().binary = ticker.display().to_string();
    lf.write(path).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o644)).unwrap();
}

/// Two users run the same group name at once, each in shared memory of its own: on the
/// machine's one /tmp and /dev/shm, neither sees, blocks or can damage the other's, and a
/// file planted under the old predictable name steers neither.
#[test]
fn two_users_run_one_group_name_at_once_and_neither_can_touch_the_others_shared_memory() {
    let Some(u) = SecondUser::create("two") else {
        return;
    };
    let group = unique_group("twousers");
    // The other user plants, before any run, an empty 0666 segment under the name iceoryx2
    // used to give the group's management segment: a launch waited on it without end.
    let planted = old_predictable_segment(&group);
    let o = u.sh(&format!("umask 0; : > {}", planted.display()));
    assert!(o.status.success());

    let mine = u.dir.join("mine.toml");
    ping_file(&mine, &group, &bin("cb-echo"), &bin("cb-ticker"));
    let theirs = u.dir.join("theirs.toml");
    ping_file(&theirs, &group, &u.bin("cb-echo"), &u.bin("cb-ticker"));
    let state_dir = u.dir.join("root-state");
    let out = u.dir.join("root-run");
    let t0 = Instant::now();
    let mut root_run = cb(&[
        "launch",
        mine.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .stdout(Stdio::null())
    .spawn()
    .unwrap();
    let their_out = u.home().join("run");
    let mut their_run = u
        .cmd(
            &u.bin("cb"),
            &[
                "launch",
                theirs.to_str().unwrap(),
                "--out",
                their_out.to_str().unwrap(),
                "--quiet",
            ],
        )
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    assert!(
        wait_members_alive(&group, &state_dir, 2, Duration::from_secs(15)),
        "root's group never came up beside the other user's"
    );
    // While both run: the other user can neither truncate root's segments nor enter root's
    // iceoryx2 root or state directory.
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(state_dir.join(format!("{group}.json"))).unwrap(),
    )
    .unwrap();
    let prefix = state["prefix"].as_str().unwrap().to_string();
    let root = state["iox_root"].as_str().unwrap().to_string();
    let segments = shm_files(&prefix);
    assert!(!segments.is_empty());
    for s in &segments {
        let p = format!("/dev/shm/{s}");
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode & 0o077, 0, "{p} has mode {mode:04o}");
    }
    let mgmt = segments
        .iter()
        .find(|s| s.ends_with(".global_mgmt"))
        .expect("a management segment");
    let len = std::fs::metadata(format!("/dev/shm/{mgmt}")).unwrap().len();
    assert!(!u
        .sh(&format!("truncate -s 0 /dev/shm/{mgmt}"))
        .status
        .success());
    assert_eq!(
        std::fs::metadata(format!("/dev/shm/{mgmt}")).unwrap().len(),
        len
    );
    assert!(!u.sh(&format!("ls {root}")).status.success());
    assert!(!u
        .sh(&format!("cat {}/{group}.json", state_dir.display()))
        .status
        .success());

    let mine_st = wait_at_most(&mut root_run, Duration::from_secs(30)).expect("root's launch hung");
    let their_st = wait_at_most(&mut their_run, Duration::from_secs(30))
        .expect("the other user's launch hung");
    eprintln!("both runs done in {:.1} s", t0.elapsed().as_secs_f64());
    assert!(mine_st.success(), "root's run failed");
    assert!(their_st.success(), "the other user's run failed");
    let _ = std::fs::remove_file(&planted);
    for (who, run) in [("root", out), ("the other user", their_out)] {
        let r = read_json(&run.join("ticker.json"));
        assert_eq!(r["sent"], r["received"], "{who}: {r}");
        assert!(r["sent"].as_u64().unwrap() > 1000, "{who}: {r}");
        assert_eq!(r["foreign"], 0, "{who}: {r}");
        assert_eq!(
            read_json(&run.join("summary.json"))["status"],
            "ok",
            "{who}"
        );
    }
    // Each run removed its domain whole: nothing of either user's runs of the group is left.
    assert!(
        group_shm_files(&group).is_empty(),
        "{:?}",
        group_shm_files(&group)
    );
    assert!(shm_files(&format!("cb{}_{group}_", u.uid)).is_empty());
    assert!(!Path::new(&root).exists(), "{root} is left");
}

/// The e-stop's bound: engaged and confirmed within it while the shared memory is whole; when
/// the management segment is truncated (what another user could do while iceoryx2 made it
/// 0666, and what a corrupted segment does), `cb estop` exits non-zero within a second, says
/// so, and reaches the robot by its second path: the bridge latches its e-stop.
#[test]
fn a_truncated_segment_leaves_the_e_stop_its_second_path_within_a_second() {
    let dir = temp_dir("estopcut");
    let group = unique_group("estopcut");
    let lf = dir.join("g.toml");
    let (a, b) = free_udp_ports();
    let (robot, bridge) = (format!("127.0.0.1:{a}"), format!("127.0.0.1:{b}"));
    let mut g = nominal_hw(&group, "realtime", (&robot, &bridge), (&bridge, &robot));
    without_rt_priority(&mut g);
    g.write(&lf).unwrap();
    let state_dir = dir.join("state");
    let out = dir.join("run");
    let mut sup = cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--duration",
        "30",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .stdout(Stdio::null())
    .spawn()
    .unwrap();
    assert!(
        wait_members_alive(&group, &state_dir, 3, Duration::from_secs(15)),
        "the group never came up"
    );
    let estop = |extra: &[&str]| {
        let mut args = vec!["estop", "--group", &group];
        args.extend_from_slice(extra);
        let t0 = Instant::now();
        let mut c = cb(&args)
            .env("CB_STATE_DIR", &state_dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let st = wait_at_most(&mut c, Duration::from_secs(10)).expect("cb estop hung");
        let took = t0.elapsed();
        let o = c.wait_with_output().unwrap();
        let said = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        eprintln!(
            "cb estop {extra:?}: {st} in {:.1} ms: {said}",
            took.as_secs_f64() * 1e3
        );
        (st, took, said)
    };
    let (st, took, said) = estop(&[]);
    assert!(st.success() && said.contains("ENGAGED"), "{said}");
    assert!(took < Duration::from_secs(1), "the e-stop took {took:?}");
    let (st, _, _) = estop(&["--release"]);
    assert!(st.success());

    // A subscriber of the robot's sensor state, opened while the shared memory is whole.
    let state = read_json(&state_dir.join(format!("{group}.json")));
    let domain = cb_runtime::Domain::from_state(&state).unwrap();
    let ctx = cb_runtime::GroupContext::new(&group, "estopwatch", &domain).unwrap();
    let mut sensor = ctx.subscriber::<SensorState>(64).unwrap();
    let mgmt = domain
        .segments()
        .into_iter()
        .find(|p| p.to_string_lossy().ends_with(".global_mgmt"))
        .expect("a management segment");
    if let Some(u) = SecondUser::create("cut") {
        // Another user cannot do it any more: the segment is 0600.
        assert!(!u
            .sh(&format!("truncate -s 0 {}", mgmt.display()))
            .status
            .success());
        assert!(std::fs::metadata(&mgmt).unwrap().len() > 0);
    }
    std::fs::OpenOptions::new()
        .write(true)
        .open(&mgmt)
        .unwrap()
        .set_len(0)
        .unwrap();
    while sensor.receive().unwrap().is_some() {}

    let (st, took, said) = estop(&[]);
    assert!(
        !st.success(),
        "cb estop claimed success on a truncated segment: {said}"
    );
    assert!(
        took < Duration::from_secs(1),
        "cb estop took {took:?} to give up"
    );
    assert!(
        said.contains("second path")
            && said.contains("cb-hw-bridge")
            && said.contains("did not open"),
        "{said}"
    );
    // The bridge latched it: the robot's sensor state says ESTOP within a second.
    let t0 = Instant::now();
    let mut latched = None;
    while t0.elapsed() < Duration::from_secs(1) && latched.is_none() {
        while let Some(s) = sensor.receive().unwrap() {
            if s.flags & sensor_flags::ESTOP != 0 {
                latched = Some(t0.elapsed());
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let latched = latched.expect("the robot's sensor state never showed the e-stop");
    eprintln!(
        "second path: cb estop gave up after {:.1} ms; the bridge's e-stop showed {:.1} ms after",
        took.as_secs_f64() * 1e3,
        latched.as_secs_f64() * 1e3
    );
    // The other tools end with an error, not a hang.
    let attached = dir.join("attached.mcap").display().to_string();
    for args in [
        vec!["status", "--group", &group],
        vec!["topic", "echo", "sensor", "--group", &group, "--count", "1"],
        vec![
            "log",
            "--group",
            &group,
            "--out",
            &attached,
            "--duration",
            "1",
        ],
    ] {
        let t0 = Instant::now();
        let mut c = cb(&args)
            .env("CB_STATE_DIR", &state_dir)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let st = wait_at_most(&mut c, Duration::from_secs(10)).expect("a tool hung");
        let err = String::from_utf8_lossy(&c.wait_with_output().unwrap().stderr).into_owned();
        eprintln!(
            "cb {args:?}: {st} after {:.1} ms: {err}",
            t0.elapsed().as_secs_f64() * 1e3
        );
        assert!(
            !st.success() && err.contains("shared memory"),
            "{args:?}: {err}"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(3),
            "{args:?} took {:?}",
            t0.elapsed()
        );
    }
    drop(sensor);
    drop(ctx);
    let o = run(cb(&["stop", "--group", &group]).env("CB_STATE_DIR", &state_dir));
    assert!(o.status.success());
    let _ = wait_at_most(&mut sup, Duration::from_secs(20)).expect("the group did not stop");
    assert!(
        group_shm_files(&group).is_empty(),
        "{:?}",
        group_shm_files(&group)
    );
    assert!(
        !domain.root().exists(),
        "{} is left",
        domain.root().display()
    );
}

/// A group name is checked with the launch file's rule before any file is read: `../x` names
/// a file outside the state directory, which another user may have written.
#[test]
fn a_group_name_that_is_a_path_is_refused_before_any_state_file_is_read() {
    let dir = temp_dir("dotdot");
    let state_dir = dir.join("state");
    std::fs::create_dir(&state_dir).unwrap();
    std::fs::set_permissions(&state_dir, std::fs::Permissions::from_mode(0o700)).unwrap();
    let mut victim = Command::new("sleep").arg("30").spawn().unwrap();
    let pid = victim.id() as i32;
    // A state file beside the state directory, naming the victim as a supervisor.
    std::fs::write(
        dir.join("planted.json"),
        serde_json::json!({
            "group": "planted",
            "supervisor_pid": pid,
            "supervisor_start": cb_runtime::process::start_time(pid),
            "members": [],
        })
        .to_string(),
    )
    .unwrap();
    for cmd in ["stop", "status", "estop"] {
        let o = run(cb(&[cmd, "--group", "../planted"]).env("CB_STATE_DIR", &state_dir));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "cb {cmd} --group ../planted succeeded");
        assert!(err.contains("must be 1-32 characters"), "cb {cmd}: {err}");
    }
    assert!(
        victim.try_wait().unwrap().is_none(),
        "cb stop signalled the planted pid"
    );
    let _ = victim.kill();
    let _ = victim.wait();
}

/// A run folder that another user made first, with `summary.json` a link to a file of root's:
/// the launch refuses the folder, naming it, and the file is untouched.
#[test]
fn a_run_folder_another_user_made_first_is_refused_and_its_link_is_not_followed() {
    let Some(u) = SecondUser::create("fold") else {
        return;
    };
    let group = unique_group("foreignrun");
    let victim = u.dir.join("victim.txt");
    std::fs::write(&victim, b"root's own file").unwrap();
    let run_dir = u.dir.join("shared").join("run");
    std::fs::create_dir(u.dir.join("shared")).unwrap();
    std::fs::set_permissions(
        u.dir.join("shared"),
        std::fs::Permissions::from_mode(0o1777),
    )
    .unwrap();
    let o = u.sh(&format!(
        "mkdir -m 777 {r} && ln -s {v} {r}/summary.json",
        r = run_dir.display(),
        v = victim.display()
    ));
    assert!(o.status.success());
    let lf = u.dir.join("g.toml");
    ping_file(&lf, &group, &bin("cb-echo"), &bin("cb-ticker"));
    let o = run(cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--out",
        run_dir.to_str().unwrap(),
    ])
    .env("CB_STATE_DIR", u.dir.join("root-state")));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "root's run used the other user's folder"
    );
    assert!(
        err.contains(&run_dir.display().to_string()) && err.contains("another user"),
        "{err}"
    );
    assert_eq!(std::fs::read(&victim).unwrap(), b"root's own file");
    assert!(group_shm_files(&group).is_empty());
}
