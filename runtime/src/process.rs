//! What `/proc/<pid>/stat` says of a process: whether it lives, whether it is stopped, and
//! when it started, so that a recorded pid is signalled only while it is still the process
//! that was recorded (the kernel gives a freed pid to later processes).

/// The fields of `/proc/<pid>/stat` from the state on (field 3), or `None` when there is no
/// such process. The command name before them may hold spaces and parentheses, so they start
/// after its last `)`.
fn stat_after_comm(pid: i32) -> Option<String> {
    if pid <= 0 {
        return None;
    }
    let st = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    st.rsplit_once(')').map(|(_, rest)| rest.to_string())
}

/// The state letter of process `pid` (`R`, `S`, `T` stopped, `Z` zombie, ...), if it exists.
pub fn state(pid: i32) -> Option<char> {
    stat_after_comm(pid)?.trim_start().chars().next()
}

/// The start time of process `pid`, in clock ticks since boot (field 22), if it exists.
pub fn start_time(pid: i32) -> Option<u64> {
    // Field 22 is the 20th from the state (field 3) on.
    stat_after_comm(pid)?
        .split_whitespace()
        .nth(19)?
        .parse()
        .ok()
}

/// Whether process `pid` exists and is not a zombie (exited, not yet reaped by its parent).
pub fn pid_alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks existence and permission.
    if pid <= 0 || unsafe { libc::kill(pid, 0) } != 0 {
        return false;
    }
    // Without /proc, the signal's answer stands.
    state(pid).is_none_or(|c| c != 'Z' && c != 'X')
}

/// Whether `pid` is still the process that was recorded with start time `recorded_start`: a
/// record without a start time, or a pid now held by a later process, is not.
pub fn same_process(pid: i32, recorded_start: Option<u64>) -> bool {
    match (recorded_start, start_time(pid)) {
        (Some(r), Some(now)) => r == now,
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pid_is_the_same_process_only_with_its_own_start_time() {
        let me = std::process::id() as i32;
        let start = start_time(me);
        assert!(start.is_some());
        assert!(same_process(me, start));
        assert!(!same_process(me, start.map(|s| s + 1)));
        assert!(!same_process(me, None));
        assert!(!same_process(-1, start));
        assert!(pid_alive(me) && !pid_alive(-1));
        assert!(matches!(state(me), Some('R' | 'S')));
    }
}
