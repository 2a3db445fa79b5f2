//! Helpers for the cross-process integration tests in this folder.
//!
//! The tests run the real binaries (`cb`, `cb-ticker`, `cb-echo`, `cb-sim`, `cb-servo`) from
//! the same target folder as the test executable, so build them first:
//! `cargo build --workspace && cargo test --workspace` (the README's test command).
//! Every file of this folder is a module of one test binary (`main.rs`), and every test uses
//! its own group name, and so its own iceoryx2 prefix and state file, and its own folder:
//! tests of all files run side by side without seeing each other ([`unique_group`] and
//! [`temp_dir`] refuse a tag that two tests picked).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;

/// The target folder holding the workspace's binaries (`target/debug`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    // target/debug/deps/<test> -> target/debug
    exe.parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf()
}

/// Path of workspace binary `name`; panics with the build command when it is missing.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.is_file(),
        "{} is not built: run `cargo build --workspace` before `cargo test --workspace`",
        p.display()
    );
    p
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("root")
        .to_path_buf()
}

/// Claims `tag` of `kind` for the calling test. Every test file is a module of one test
/// binary, so two tests that picked the same tag would share a group or a folder while they
/// run side by side: the second one to claim it fails here, naming both. A test may claim its
/// own tag again (helpers recompute names).
fn claim(kind: &str, tag: &str) {
    static CLAIMED: Mutex<BTreeMap<String, String>> = Mutex::new(BTreeMap::new());
    let me = std::thread::current()
        .name()
        .unwrap_or("<unnamed thread>")
        .to_string();
    let mut claimed = CLAIMED.lock().unwrap_or_else(|e| e.into_inner());
    let owner = claimed
        .entry(format!("{kind} {tag}"))
        .or_insert_with(|| me.clone());
    assert_eq!(
        *owner, me,
        "{kind} tag `{tag}` is used by two tests of this binary: give one of them another"
    );
}

/// A shipped launch file (`assets/launch/NAME`), to change through the launch API before it
/// is written ([`cb_runtime::LaunchFile::write`]) for `cb launch`.
pub fn shipped_launch(name: &str) -> cb_runtime::LaunchFile {
    cb_runtime::LaunchFile::load(&repo_root().join("assets/launch").join(name))
        .expect("a shipped launch file parses")
}

/// The learner of a shipped main-job file shortened to `explore` exploration samples and
/// `trials` learning trials.
pub fn shorten_learner(lf: &mut cb_runtime::LaunchFile, explore: u32, trials: u32) {
    let l = lf.member_mut("learner").expect("the file has a learner");
    l.set_arg("--explore", explore.to_string());
    l.set_arg("--trials", trials.to_string());
}

/// Every member of `lf` at the default scheduling and so of the soft class (10 s stall
/// limit): for tests that run beside others on two cores, where the hard class's 300 ms
/// limit would measure the machine's load.
pub fn without_rt_priority(lf: &mut cb_runtime::LaunchFile) {
    for m in &mut lf.members {
        m.rt_priority = None;
    }
}

/// A group name unique to this test process and `tag`.
pub fn unique_group(tag: &str) -> String {
    claim("group", tag);
    format!("t{}{}", std::process::id(), tag)
}

/// A fresh temporary folder for one test.
pub fn temp_dir(tag: &str) -> PathBuf {
    claim("folder", tag);
    let d = std::env::temp_dir().join(format!("cbtest-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// `cb` with `args`, run from the repository root, with its own state folder.
pub fn cb(args: &[&str]) -> Command {
    let mut c = Command::new(bin("cb"));
    c.args(args).current_dir(repo_root());
    c
}

/// Runs a command and returns its output, printing it for the test log.
pub fn run(c: impl std::borrow::BorrowMut<Command>) -> Output {
    let mut c = c;
    let c: &mut Command = c.borrow_mut();
    let o = c.output().expect("spawn");
    eprintln!("--- stdout\n{}", String::from_utf8_lossy(&o.stdout));
    eprintln!("--- stderr\n{}", String::from_utf8_lossy(&o.stderr));
    o
}

/// Reads a JSON file.
pub fn read_json(p: &Path) -> serde_json::Value {
    let txt = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&txt).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The rows of a CSV file without its header line, each split at the commas.
pub fn read_csv_rows(p: &Path) -> Vec<Vec<String>> {
    let txt = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    txt.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

/// The shipped ping pair (assets/launch/ping.toml) as group `group` in `mode`, with no
/// duration of its own, the workspace's binaries, the echo restarted twice at most and the
/// ticker run with `ticker_args`.
pub fn ping_group(group: &str, mode: &str, ticker_args: &[&str]) -> cb_runtime::LaunchFile {
    let mut lf = shipped_launch("ping.toml");
    lf.group = group.to_string();
    lf.mode = mode.parse().expect("a mode");
    lf.duration_s = None;
    without_rt_priority(&mut lf);
    let echo = lf.member_mut("echo").expect("the file has an echo");
    echo.binary = bin("cb-echo").display().to_string();
    echo.restart_limit = 2;
    let ticker = lf.member_mut("ticker").expect("the file has a ticker");
    ticker.binary = bin("cb-ticker").display().to_string();
    ticker.args = ticker_args.iter().map(|a| a.to_string()).collect();
    lf
}

/// [`ping_group`] written into `dir`; its path.
pub fn ping_launch(dir: &Path, group: &str, mode: &str, ticker_args: &[&str]) -> PathBuf {
    let p = dir.join(format!("{group}.toml"));
    ping_group(group, mode, ticker_args)
        .write(&p)
        .expect("write launch file");
    p
}

/// The shipped stepping-nominal-hw.toml (robot-emu, hw-bridge, servo) as group `group` in
/// `mode`: the robot listens on `robot.0` and sends to `robot.1`, the bridge listens on
/// `bridge.0` and sends to `bridge.1` (socket addresses).
pub fn nominal_hw(
    group: &str,
    mode: &str,
    robot: (&str, &str),
    bridge: (&str, &str),
) -> cb_runtime::LaunchFile {
    let mut lf = shipped_launch("stepping-nominal-hw.toml");
    lf.group = group.to_string();
    lf.mode = mode.parse().expect("a mode");
    let emu = lf
        .member_mut("robot-emu")
        .expect("the file has a robot-emu");
    emu.set_arg("--listen", robot.0);
    emu.set_arg("--bridge", robot.1);
    let hb = lf
        .member_mut("hw-bridge")
        .expect("the file has a hw-bridge");
    hb.set_arg("--listen", bridge.0);
    hb.set_arg("--robot", bridge.1);
    lf
}

/// Files of `group`'s runs by this user in /dev/shm: every run's domain prefix starts
/// `cb<uid>_<group>_` ([`cb_runtime::domain`]).
pub fn group_shm_files(group: &str) -> Vec<String> {
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    shm_files(&format!("cb{uid}_{group}_"))
}

/// A domain of its own for a test that starts members by hand (removed when dropped), and the
/// environment that gives it to a member.
pub fn scratch_domain(group: &str) -> cb_runtime::domain::ScratchDomain {
    cb_runtime::domain::ScratchDomain::new(group).expect("a scratch iceoryx2 domain")
}

/// The environment that gives `d` to a member started by hand.
pub fn domain_env(d: &cb_runtime::Domain) -> [(&'static str, String); 2] {
    [
        (cb_runtime::domain::PREFIX_ENV, d.prefix().to_string()),
        (cb_runtime::domain::ROOT_ENV, d.root().display().to_string()),
    ]
}

/// Files of `prefix` in /dev/shm.
pub fn shm_files(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// `CLOCK_MONOTONIC` now, ns (the clock of the supervisor's event stamps).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Polls `cb status` (state folder `state_dir`) every 50 ms until at least `n` members of
/// `group` are alive; false if that does not happen within `timeout`.
pub fn wait_members_alive(
    group: &str,
    state_dir: &Path,
    n: usize,
    timeout: std::time::Duration,
) -> bool {
    let t0 = std::time::Instant::now();
    while t0.elapsed() < timeout {
        std::thread::sleep(std::time::Duration::from_millis(50));
        let o = cb(&["status", "--group", group, "--json"])
            .env("CB_STATE_DIR", state_dir)
            .output()
            .expect("spawn cb status");
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_default();
        let alive = v[0]["members"]
            .as_array()
            .map_or(0, |m| m.iter().filter(|m| m["alive"] == true).count());
        if alive >= n {
            return true;
        }
    }
    false
}

/// Two free UDP ports on loopback (bound, read, released).
pub fn free_udp_ports() -> (u16, u16) {
    let a = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    let b = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    (
        a.local_addr().expect("addr").port(),
        b.local_addr().expect("addr").port(),
    )
}

/// Names and pids of the members of `group` once all `n` are started, from the supervisor's
/// state file in `state_dir` (polled every 20 ms); panics when that takes longer than `timeout`.
pub fn member_pids(
    state_dir: &Path,
    group: &str,
    n: usize,
    timeout: std::time::Duration,
) -> Vec<(String, i32)> {
    let state = state_dir.join(format!("{group}.json"));
    let t0 = std::time::Instant::now();
    while t0.elapsed() < timeout {
        std::thread::sleep(std::time::Duration::from_millis(20));
        let Ok(txt) = std::fs::read_to_string(&state) else {
            continue;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&txt) else {
            continue;
        };
        let ms = v["members"].as_array().cloned().unwrap_or_default();
        if ms.len() == n && ms.iter().all(|m| m["pid"].as_i64().unwrap_or(0) > 0) {
            return ms
                .iter()
                .map(|m| {
                    (
                        m["name"].as_str().unwrap_or_default().to_string(),
                        m["pid"].as_i64().unwrap_or(0) as i32,
                    )
                })
                .collect();
        }
    }
    panic!("group `{group}` never came up");
}

/// The first `died` event of member `member` in a run's `summary.json`; panics without one.
pub fn death_event(summary: &serde_json::Value, member: &str) -> serde_json::Value {
    summary["events"]
        .as_array()
        .into_iter()
        .flatten()
        .find(|e| e["member"] == member && e["what"] == "died")
        .unwrap_or_else(|| panic!("no death event of `{member}`: {summary}"))
        .clone()
}

/// The pid of member `name` in [`member_pids`]'s answer.
pub fn pid_of(pids: &[(String, i32)], name: &str) -> i32 {
    pids.iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("no member `{name}`"))
        .1
}

/// Every file under `root`, relative to it, sorted.
pub fn experiment_files(root: &std::path::Path) -> Vec<std::path::PathBuf> {
    fn walk(root: &std::path::Path, at: &std::path::Path, v: &mut Vec<std::path::PathBuf>) {
        for e in std::fs::read_dir(at).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, v);
            } else {
                v.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut v = Vec::new();
    walk(root, root, &mut v);
    v.sort();
    v
}

/// `merged` holds every file of `whole`, byte for byte, but summary.json's wall time (and the
/// merge's own shard.json, which holds wall-clock stamps).
pub fn assert_same_experiment(whole: &std::path::Path, merged: &std::path::Path) {
    let want = experiment_files(whole);
    assert_eq!(
        want,
        experiment_files(merged),
        "the merged folder holds other files"
    );
    for f in &want {
        let (x, y) = (
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(merged.join(f)).unwrap(),
        );
        if f.ends_with("shard.json") {
            continue;
        }
        if f.ends_with("summary.json") {
            let strip = |b: &[u8]| {
                let mut v: serde_json::Value = serde_json::from_slice(b).unwrap();
                v.as_object_mut().unwrap().remove("wall_s");
                v
            };
            assert_eq!(strip(&x), strip(&y), "{}", f.display());
        } else {
            assert!(x == y, "{} differs", f.display());
        }
    }
}

/// Runs `ip ARGS`, asserting it succeeds.
pub fn ip(args: &[&str]) {
    let o = run(std::process::Command::new("ip").args(args));
    assert!(
        o.status.success(),
        "ip {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Two network namespaces joined by a veth pair: `a` holds 10.X.0.1, `b` 10.X.0.2. Removed on drop.
pub struct Namespaces {
    /// The first namespace's name.
    pub a: String,
    /// The second's.
    pub b: String,
}

impl Namespaces {
    /// Creates them (root), tagged `tag` (one letter).
    pub fn new(tag: &str) -> Self {
        let id = std::process::id() % 200 + 20;
        let (a, b) = (format!("cb{tag}{id}a"), format!("cb{tag}{id}b"));
        let (va, vb) = (format!("v{tag}{id}a"), format!("v{tag}{id}b"));
        let _ = run(std::process::Command::new("ip").args(["netns", "del", &a]));
        let _ = run(std::process::Command::new("ip").args(["netns", "del", &b]));
        ip(&["netns", "add", &a]);
        ip(&["netns", "add", &b]);
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb]);
        ip(&["link", "set", &va, "netns", &a]);
        ip(&["link", "set", &vb, "netns", &b]);
        for (ns, dev, addr) in [
            (&a, &va, format!("10.{id}.0.1/24")),
            (&b, &vb, format!("10.{id}.0.2/24")),
        ] {
            ip(&["-n", ns, "addr", "add", &addr, "dev", dev]);
            ip(&["-n", ns, "link", "set", dev, "up"]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        Self { a, b }
    }

    /// The address of end `which` (1: in `a`, 2: in `b`).
    pub fn addr(&self, which: u8) -> String {
        format!("10.{}.0.{which}", std::process::id() % 200 + 20)
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        // Deleting a namespace removes its end of the veth pair, and with it the other end.
        let _ = run(std::process::Command::new("ip").args(["netns", "del", &self.a]));
        let _ = run(std::process::Command::new("ip").args(["netns", "del", &self.b]));
    }
}

/// `cb launch` inside namespace `ns`.
pub fn cb_in(ns: &str, args: &[&str]) -> std::process::Command {
    let mut c = std::process::Command::new("ip");
    c.args(["netns", "exec", ns])
        .arg(bin("cb"))
        .args(args)
        .current_dir(repo_root());
    c
}

/// A raw IPv4 socket for UDP (root only): what a host that can spoof a source address sends
/// with ([`send_spoofed`]).
pub fn raw_udp_socket() -> i32 {
    // SAFETY: plain socket call.
    let raw = unsafe { libc::socket(libc::AF_INET, libc::SOCK_RAW, libc::IPPROTO_UDP) };
    assert!(
        raw >= 0,
        "a raw socket needs root: {}",
        std::io::Error::last_os_error()
    );
    raw
}

/// Sends `payload` to 127.0.0.1:`dst_port` as if from 127.0.0.1:`src_port`, through the raw
/// socket `raw`.
pub fn send_spoofed(raw: i32, src_port: u16, dst_port: u16, payload: &[u8]) {
    let mut d = Vec::with_capacity(8 + payload.len());
    d.extend_from_slice(&src_port.to_be_bytes());
    d.extend_from_slice(&dst_port.to_be_bytes());
    d.extend_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
    d.extend_from_slice(&[0, 0]); // no checksum (IPv4 allows it)
    d.extend_from_slice(payload);
    let addr = libc::sockaddr_in {
        sin_family: libc::AF_INET as libc::sa_family_t,
        sin_port: 0,
        sin_addr: libc::in_addr {
            s_addr: u32::from_ne_bytes([127, 0, 0, 1]),
        },
        sin_zero: [0; 8],
    };
    // SAFETY: a valid buffer and address of the given sizes.
    let r = unsafe {
        libc::sendto(
            raw,
            d.as_ptr().cast(),
            d.len(),
            0,
            (&addr as *const libc::sockaddr_in).cast(),
            std::mem::size_of::<libc::sockaddr_in>() as u32,
        )
    };
    assert_eq!(
        r as usize,
        d.len(),
        "raw send: {}",
        std::io::Error::last_os_error()
    );
}

/// Captures for `dur` the UDP payloads that cross loopback from port `src` to port `dst`,
/// handing each to `each` (an `AF_PACKET` socket on `lo`: root only, what a host that sees the
/// robot's network captures). Returns how many it saw.
pub fn sniff_udp(
    src: u16,
    dst: u16,
    dur: std::time::Duration,
    mut each: impl FnMut(&[u8]),
) -> usize {
    const ETH_P_IP: u16 = 0x0800;
    // SAFETY: plain socket call.
    let fd = unsafe {
        libc::socket(
            libc::AF_PACKET,
            libc::SOCK_DGRAM,
            i32::from(ETH_P_IP.to_be()),
        )
    };
    assert!(
        fd >= 0,
        "a packet socket needs root: {}",
        std::io::Error::last_os_error()
    );
    let lo = std::ffi::CString::new("lo").unwrap();
    // SAFETY: a valid C string.
    let ifindex = unsafe { libc::if_nametoindex(lo.as_ptr()) };
    let mut sll: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
    sll.sll_family = libc::AF_PACKET as u16;
    sll.sll_protocol = ETH_P_IP.to_be();
    sll.sll_ifindex = ifindex as i32;
    // SAFETY: a valid sockaddr_ll of its size.
    let r = unsafe {
        libc::bind(
            fd,
            (&sll as *const libc::sockaddr_ll).cast(),
            std::mem::size_of::<libc::sockaddr_ll>() as u32,
        )
    };
    assert_eq!(r, 0, "bind to lo: {}", std::io::Error::last_os_error());
    let tv = libc::timeval {
        tv_sec: 0,
        tv_usec: 20_000,
    };
    // SAFETY: a valid timeval of its size.
    unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVTIMEO,
            (&tv as *const libc::timeval).cast(),
            std::mem::size_of::<libc::timeval>() as u32,
        )
    };
    let mut buf = vec![0u8; 4096];
    let t0 = std::time::Instant::now();
    let mut seen = 0;
    while t0.elapsed() < dur {
        let mut from: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        let mut len = std::mem::size_of::<libc::sockaddr_ll>() as u32;
        // SAFETY: a valid buffer and address of the given sizes.
        let n = unsafe {
            libc::recvfrom(
                fd,
                buf.as_mut_ptr().cast(),
                buf.len(),
                0,
                (&mut from as *mut libc::sockaddr_ll).cast(),
                &mut len,
            )
        };
        // Each loopback packet passes twice: as sent and as received; take it once.
        if n <= 0 || from.sll_pkttype == libc::PACKET_OUTGOING {
            continue;
        }
        let p = &buf[..n as usize];
        if p.len() < 28 || p[0] >> 4 != 4 || p[9] != 17 {
            continue;
        }
        let ihl = usize::from(p[0] & 0x0f) * 4;
        if p.len() < ihl + 8 {
            continue;
        }
        let (sp, dp) = (
            u16::from_be_bytes([p[ihl], p[ihl + 1]]),
            u16::from_be_bytes([p[ihl + 2], p[ihl + 3]]),
        );
        if sp == src && dp == dst {
            seen += 1;
            each(&p[ihl + 8..]);
        }
    }
    // SAFETY: the socket opened above.
    unsafe { libc::close(fd) };
    seen
}
