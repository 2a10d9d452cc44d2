//! Scale measurement: how fast a fleet of N vehicles runs when every one
//! streams its telemetry to one ground station over loopback UDP.
//!
//!     cargo build --release -p mavdock-sitl --example scale
//!     taskset -c 0 target/release/examples/scale [VEHICLES] [WALL_S] [--no-telemetry] [--pack]
//!
//! The fleet runs at the highest speed-up the configuration allows, so the
//! simulation clock advances as fast as one core can step it; the achieved
//! speed-up is simulated seconds over wall seconds. Every vehicle streams at
//! the default rates from boot (`streams_on`: HEARTBEAT, SYS_STATUS,
//! GLOBAL_POSITION_INT, LOCAL_POSITION_NED, GPS_RAW_INT, VFR_HUD at 10 Hz,
//! ATTITUDE at 4 Hz, the rest at 1 Hz, one datagram each, as ArduPilot
//! sends them) to one ground-station socket, drained by a thread of this
//! process (so on one core the receiving is paid for too), which polls the
//! socket every millisecond instead of blocking in recv (woken by every
//! datagram it would preempt the simulation each time, which a ground
//! station on its own core does not). `--pack`: `pack_datagrams`, the
//! frames due at one instant to one peer in one datagram.
//!
//! On a shared machine the process gets only part of its core, so it also
//! prints simulated seconds per CPU second it used (user + system, all its
//! threads): the speed-up one whole core would give, and the thread
//! switches per simulated second.

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use mavdock_sitl::{Fleet, FleetConfig};

/// How long the ground-station thread sleeps when its socket is empty.
const RECV_POLL: Duration = Duration::from_millis(1);

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let telemetry = !args.iter().any(|a| a == "--no-telemetry");
    let pack = args.iter().any(|a| a == "--pack");
    let nums: Vec<&String> = args.iter().filter(|a| !a.starts_with("--")).collect();
    let vehicles: usize = nums.first().map_or(Ok(255), |s| s.parse())?;
    let wall_s: f64 = nums.get(1).map_or(Ok(10.0), |s| s.parse())?;

    let gcs = UdpSocket::bind("127.0.0.1:0")?;
    // Polled, not blocking: a receiver blocked in recv is woken by every
    // datagram and, on the one core, preempts the simulation each time; a
    // ground station on its own core would not. 1 ms between polls is
    // ~50 datagrams at 255 vehicles x 20x, far below the socket buffer.
    gcs.set_nonblocking(true)?;
    // A deep receive buffer (up to the host's net.core.rmem_max): the
    // drain thread may lose the core for a few ms on a busy machine, and
    // the default buffer holds only ~3 ms of a 255-vehicle stream.
    set_rcvbuf(&gcs, 16 << 20);
    let mut cfg = FleetConfig::grid(vehicles, 10.0);
    cfg.speedup = 10_000.0; // the most FleetConfig::validate allows: as fast as it can
    cfg.streams_on = telemetry;
    cfg.pack_datagrams = pack;
    cfg.gcs = Some(gcs.local_addr()?);

    let stop = Arc::new(AtomicBool::new(false));
    let (datagrams, bytes) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let drain = {
        let (stop, datagrams, bytes) = (stop.clone(), datagrams.clone(), bytes.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            while !stop.load(Ordering::Relaxed) {
                match gcs.recv(&mut buf) {
                    Ok(n) => {
                        datagrams.fetch_add(1, Ordering::Relaxed);
                        bytes.fetch_add(n as u64, Ordering::Relaxed);
                    }
                    Err(_) => std::thread::sleep(RECV_POLL),
                }
            }
        })
    };

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let (sim_s, wall) = rt.block_on(async {
        let fleet = Fleet::start(cfg).await?;
        // Past the first second (sockets, first streams) before measuring.
        tokio::time::sleep(Duration::from_millis(500)).await;
        let (c0, x0, e0) = (cpu_s(), switches(), rcvbuf_errors());
        let (t0, s0, d0, b0) = (
            Instant::now(),
            fleet.sim_time_s(),
            datagrams.load(Ordering::Relaxed),
            bytes.load(Ordering::Relaxed),
        );
        // A blocking sleep of this (non-worker) thread: a tokio timer's
        // wake-up waits for a worker to poll the timers, which with the
        // simulation busy on one core came seconds late.
        std::thread::sleep(Duration::from_secs_f64(wall_s));
        let wall = t0.elapsed().as_secs_f64();
        let sim = fleet.sim_time_s() - s0;
        let cpu = cpu_s() - c0;
        let csw = switches() - x0;
        let lost = rcvbuf_errors() - e0;
        let got = datagrams.load(Ordering::Relaxed) - d0;
        let got_bytes = bytes.load(Ordering::Relaxed) - b0;
        fleet.shutdown().await?;
        anyhow::Ok(((sim, got, got_bytes, cpu, csw, lost), wall))
    })?;
    stop.store(true, Ordering::Relaxed);
    let _ = drain.join();
    let (sim, got, got_bytes, cpu, csw, lost) = sim_s;
    println!(
        "{vehicles} vehicles, telemetry {}{}: {sim:.1} s simulated in {wall:.1} s wall = {:.1}x speed-up \
         ({cpu:.1} CPU s: {:.1}x per CPU second); ground station received {got} datagrams ({:.0}/s wall, {:.1} per vehicle per simulated s), {:.0} bytes per vehicle per simulated s; {:.0} thread switches per simulated s; {lost} datagrams lost to full receive buffers (host-wide)",
        if telemetry { "on" } else { "off" },
        if pack { ", packed" } else { "" },
        sim / wall,
        sim / cpu.max(1e-9),
        got as f64 / wall,
        got as f64 / vehicles as f64 / sim.max(1e-9),
        got_bytes as f64 / vehicles as f64 / sim.max(1e-9),
        csw / sim.max(1e-9),
    );
    Ok(())
}

/// CPU seconds (user + system) this process has used so far.
fn cpu_s() -> f64 {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: getrusage only writes the struct it is given.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } == 0 {
            let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
            return t(u.ru_utime) + t(u.ru_stime);
        }
    }
    f64::NAN
}

/// Context switches (voluntary + involuntary) of this process so far: each
/// is a thread giving up or losing the core, the cost a needless wake-up adds.
fn switches() -> f64 {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: getrusage only writes the struct it is given.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } == 0 {
            return (u.ru_nvcsw + u.ru_nivcsw) as f64;
        }
    }
    f64::NAN
}

/// Asks for a receive buffer of `bytes` (the kernel caps it at rmem_max).
fn set_rcvbuf(socket: &UdpSocket, bytes: i32) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        let bytes: libc::c_int = bytes;
        // SAFETY: setsockopt reads one c_int from the pointer given.
        unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                &bytes as *const libc::c_int as *const libc::c_void,
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            );
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (socket, bytes);
}

/// UDP datagrams the host dropped so far because a receive buffer was
/// full (/proc/net/snmp Udp RcvbufErrors); 0 where unknown.
fn rcvbuf_errors() -> u64 {
    let Ok(snmp) = std::fs::read_to_string("/proc/net/snmp") else {
        return 0;
    };
    let mut udp = snmp.lines().filter(|l| l.starts_with("Udp: "));
    let (Some(names), Some(values)) = (udp.next(), udp.next()) else {
        return 0;
    };
    names
        .split_whitespace()
        .zip(values.split_whitespace())
        .find(|(n, _)| *n == "RcvbufErrors")
        .and_then(|(_, v)| v.parse().ok())
        .unwrap_or(0)
}
