//! The memory a run may use, checked before it allocates: a lattice, an image or a
//! recording's decoded frames that would not fit is refused with the estimate, instead of
//! failing halfway (or aborting on an allocation) after minutes of work.
//!
//! What is available is the least of what the system can give (`MemAvailable` in
//! `/proc/meminfo`), what this process's cgroup still allows (v2 `memory.max` −
//! `memory.current`, or v1 `memory.limit_in_bytes` − `memory.usage_in_bytes`: a Slurm job's or
//! a container's limit) and what its address-space limit leaves (`ulimit -v`, RLIMIT_AS, less
//! the current `VmSize`). Where none can be read (not Linux), nothing is refused.

/// Memory available to this process and what limits it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Available {
    pub bytes: u64,
    /// Which limit: `MemAvailable`, `the cgroup limit` or `the address-space limit`.
    pub source: &'static str,
}

fn read_u64(path: &str) -> Option<u64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// A `Name:   N kB` line of a /proc file, in bytes.
fn proc_kb(path: &str, key: &str) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let line = text.lines().find(|l| l.starts_with(key))?;
    let kb: u64 = line[key.len()..]
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb * 1024)
}

/// What this process's cgroup still allows: its memory limit less its usage (v2, or the v1
/// memory controller); None without a limit.
fn cgroup_left() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    for line in text.lines() {
        let mut parts = line.splitn(3, ':');
        let (_, controllers, path) = (parts.next()?, parts.next()?, parts.next()?);
        let (max, cur) = if controllers.is_empty() {
            let d = format!("/sys/fs/cgroup{path}");
            let max = std::fs::read_to_string(format!("{d}/memory.max")).ok()?;
            let max: u64 = max.trim().parse().ok()?; // "max": no limit
            (max, read_u64(&format!("{d}/memory.current"))?)
        } else if controllers.split(',').any(|c| c == "memory") {
            let d = format!("/sys/fs/cgroup/memory{path}");
            let max = read_u64(&format!("{d}/memory.limit_in_bytes"))
                .or_else(|| read_u64("/sys/fs/cgroup/memory/memory.limit_in_bytes"))?;
            let cur = read_u64(&format!("{d}/memory.usage_in_bytes"))
                .or_else(|| read_u64("/sys/fs/cgroup/memory/memory.usage_in_bytes"))?;
            (max, cur)
        } else {
            continue;
        };
        // v1 reports "no limit" as a huge number.
        if max < (1 << 60) {
            return Some(max.saturating_sub(cur));
        }
    }
    None
}

fn address_space_left() -> Option<u64> {
    let mut l = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes into the struct it is given.
    if unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut l) } != 0 || l.rlim_cur == libc::RLIM_INFINITY
    {
        return None;
    }
    let used = proc_kb("/proc/self/status", "VmSize:").unwrap_or(0);
    Some(l.rlim_cur.saturating_sub(used))
}

/// The memory this process can still allocate, if any limit can be read.
pub fn available() -> Option<Available> {
    [
        proc_kb("/proc/meminfo", "MemAvailable:").map(|b| (b, "MemAvailable in /proc/meminfo")),
        cgroup_left().map(|b| (b, "the cgroup's memory limit")),
        address_space_left().map(|b| (b, "the address-space limit (ulimit -v)")),
    ]
    .into_iter()
    .flatten()
    .min_by_key(|(b, _)| *b)
    .map(|(bytes, source)| Available { bytes, source })
}

/// `bytes` in GiB (MiB below one), for messages.
pub fn human(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= (1u64 << 30) as f64 {
        format!("{:.1} GiB", b / (1u64 << 30) as f64)
    } else {
        format!("{:.0} MiB", (b / (1u64 << 20) as f64).max(1.0))
    }
}

/// Whether `need` bytes fit in what is available; if not, why, with both numbers.
pub fn fits(need: u64) -> Result<(), String> {
    match available() {
        Some(a) if need > a.bytes => Err(format!(
            "needs about {} but {} are available ({})",
            human(need),
            human(a.bytes),
            a.source
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_machine_reports_some_available_memory_and_refuses_more_than_it_has() {
        let a = available().expect("Linux reports MemAvailable");
        assert!(a.bytes > 0);
        assert!(fits(1 << 20).is_ok(), "a MiB fits");
        let e = fits(u64::MAX / 2).unwrap_err();
        assert!(
            e.contains("needs about") && e.contains("available ("),
            "{e}"
        );
        assert_eq!(human(3 << 29), "1.5 GiB");
        assert_eq!(human(5 << 20), "5 MiB");
    }
}
