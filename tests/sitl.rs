//! End to end: `deckland fly` against `deckland sitl` over loopback UDP, through a proxy that
//! loses 5 % of the datagrams and adds 50 ms latency spikes, with a pymavlink ground station
//! (signed) enabling autonomy. Real time: each landing takes about ten seconds.

use std::collections::VecDeque;
use std::io::Read;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn deckland(args: &[String]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_deckland"))
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start deckland")
}

/// Counters of the lossy proxy.
#[derive(Debug, Default, Clone, Copy)]
struct ProxyStats {
    forwarded: u64,
    dropped: u64,
    delayed: u64,
}

/// A UDP proxy between a client (the first peer that sends to `listen`) and `server`: each
/// datagram is lost with probability `loss`; for 50 ms of every second every datagram is held
/// back 50 ms.
fn spawn_proxy(
    listen: u16,
    server: SocketAddr,
    loss: f64,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<ProxyStats> {
    let front = UdpSocket::bind(("127.0.0.1", listen)).unwrap();
    let back = UdpSocket::bind("127.0.0.1:0").unwrap();
    front.set_nonblocking(true).unwrap();
    back.set_nonblocking(true).unwrap();
    std::thread::spawn(move || {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut client: Option<SocketAddr> = None;
        let mut queue: VecDeque<(Instant, bool, Vec<u8>)> = VecDeque::new();
        let mut stats = ProxyStats::default();
        let t0 = Instant::now();
        let mut buf = vec![0u8; 65_536];
        while !stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            let in_spike = t0.elapsed().as_millis() % 1000 < 50;
            let mut got = false;
            for (sock, to_server) in [(&front, true), (&back, false)] {
                while let Ok((n, from)) = sock.recv_from(&mut buf) {
                    got = true;
                    if to_server {
                        client = Some(from);
                    }
                    if rng.random_bool(loss) {
                        stats.dropped += 1;
                        continue;
                    }
                    let due = if in_spike {
                        stats.delayed += 1;
                        now + Duration::from_millis(50)
                    } else {
                        now
                    };
                    queue.push_back((due, to_server, buf[..n].to_vec()));
                }
            }
            // In order: a held datagram holds back those behind it, as a congested link does.
            while queue.front().is_some_and(|(due, _, _)| *due <= now) {
                let (_, to_server, d) = queue.pop_front().unwrap();
                let r = if to_server {
                    back.send_to(&d, server)
                } else if let Some(c) = client {
                    front.send_to(&d, c)
                } else {
                    continue;
                };
                if r.is_ok() {
                    stats.forwarded += 1;
                }
            }
            if !got {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
        stats
    })
}

fn output(mut c: Child, timeout: Duration) -> (bool, String, String) {
    let end = Instant::now() + timeout;
    loop {
        if let Some(status) = c.try_wait().unwrap() {
            let mut out = String::new();
            let mut err = String::new();
            c.stdout.take().unwrap().read_to_string(&mut out).unwrap();
            c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
            return (status.success(), out, err);
        }
        if Instant::now() > end {
            let _ = c.kill();
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

struct Flight {
    summary: serde_json::Value,
    sitl_out: String,
    fly_report: serde_json::Value,
    gcs: serde_json::Value,
    proxy: ProxyStats,
    series: String,
    /// What `deckland replay` said of fly's flight log.
    replay: String,
}

/// How fly reaches sitl's autopilot port.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Route {
    /// Through the lossy proxy (5 % loss, 50 ms spikes).
    Lossy,
    /// Through MAVProxy (from the ci/ venv).
    MavProxy,
    /// Through the lossy proxy, flown by the flight binary `deckland-fly` (no simulator in it)
    /// instead of `deckland fly`, configured by `deckland onboard-config`'s file.
    FlightBinary,
}

/// The flight binary, built beside `deckland` (`ci/test` builds it: `cargo build -p
/// deckland-onboard --bins`).
fn flight_binary() -> PathBuf {
    let p = Path::new(env!("CARGO_BIN_EXE_deckland")).with_file_name("deckland-fly");
    assert!(
        p.exists(),
        "{}: build it first (cargo build --release -p deckland-onboard --bins)",
        p.display()
    );
    p
}

fn mavproxy() -> PathBuf {
    repo().join(".venv/bin/mavproxy.py")
}

fn fly_against_sitl(name: &str, faults: Option<&str>, duration_s: f64) -> Flight {
    fly_routed(name, faults, duration_s, Route::Lossy, &[])
}

/// One real-time flight at a time: they need the CPU (2 cores here), and their ports are
/// picked free just before use.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// `extra`: more options for `deckland fly`.
fn fly_routed(
    name: &str,
    faults: Option<&str>,
    duration_s: f64,
    route: Route,
    extra: &[&str],
) -> Flight {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("sitl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (ap, proxy_port, cam, gcs) = (
        free_udp_port(),
        free_udp_port(),
        free_tcp_port(),
        free_udp_port(),
    );
    let key = dir.join("gcs.key");
    std::fs::write(&key, "deck landing\n").unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let lossy = matches!(route, Route::Lossy | Route::FlightBinary);
    let loss = if lossy { 0.05 } else { 0.0 };
    let proxy =
        lossy.then(|| spawn_proxy(proxy_port, ([127, 0, 0, 1], ap).into(), loss, stop.clone()));
    let sitl = deckland(&[
        "sitl".into(),
        "--mavlink".into(),
        format!("udpin:127.0.0.1:{ap}"),
        "--camera".into(),
        format!("127.0.0.1:{cam}"),
        "--out".into(),
        dir.join("sitl").to_string_lossy().into_owned(),
    ]);
    std::thread::sleep(Duration::from_millis(300));
    let router = (route == Route::MavProxy).then(|| {
        Command::new(mavproxy())
            .args([
                format!("--master=udpout:127.0.0.1:{ap}"),
                format!("--out=udpin:127.0.0.1:{proxy_port}"),
                "--daemon".into(),
                "--non-interactive".into(),
                format!("--state-basedir={}", dir.display()),
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start MAVProxy")
    });
    if router.is_some() {
        std::thread::sleep(Duration::from_secs(2));
    }
    let mut fly_args: Vec<String> = if route == Route::FlightBinary {
        assert!(faults.is_none(), "fault drills need `deckland fly`");
        let setup = dir.join("onboard.toml");
        let o = Command::new(env!("CARGO_BIN_EXE_deckland"))
            .args(["onboard-config", "paper-moving"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::write(&setup, &o.stdout).unwrap();
        vec!["--setup".into(), setup.to_string_lossy().into_owned()]
    } else {
        vec!["fly".into()]
    };
    let (autopilot, gcs_ep, camera) = (
        format!("udpout:127.0.0.1:{proxy_port}"),
        format!("udpin:127.0.0.1:{gcs}"),
        format!("tcp:127.0.0.1:{cam}"),
    );
    if route == Route::MavProxy {
        // Everything from the configuration file's [onboard] table (the key relative to it).
        let cfg = dir.join("fly.toml");
        std::fs::write(
            &cfg,
            format!(
                "base = \"paper-moving\"\n[onboard]\nautopilot = \"{autopilot}\"\n\
                 gcs = \"{gcs_ep}\"\ncamera = \"{camera}\"\ngcs_key = \"gcs.key\"\n"
            ),
        )
        .unwrap();
        fly_args.extend(["--config".into(), cfg.to_string_lossy().into_owned()]);
    } else {
        fly_args.extend([
            "--autopilot".into(),
            autopilot,
            "--gcs".into(),
            gcs_ep,
            "--camera".into(),
            camera,
            "--gcs-key".into(),
            key.to_string_lossy().into_owned(),
        ]);
    }
    fly_args.extend(["--duration".into(), format!("{duration_s}")]);
    fly_args.extend(extra.iter().map(|a| a.to_string()));
    let fly_log = dir.join("fly/flight.mcap");
    fly_args.extend(["--log".into(), fly_log.to_string_lossy().into_owned()]);
    if let Some(plan) = faults {
        let p = dir.join("faults.toml");
        std::fs::write(&p, plan).unwrap();
        fly_args.extend(["--faults".to_string(), p.to_string_lossy().into_owned()]);
    }
    let fly = if route == Route::FlightBinary {
        Command::new(flight_binary())
            .args(&fly_args)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start deckland-fly")
    } else {
        deckland(&fly_args)
    };
    std::thread::sleep(Duration::from_millis(300));
    let gcs_py = Command::new(repo().join(".venv/bin/python"))
        .arg(repo().join("tests/py/mav_gcs_fly.py"))
        .arg(format!("udpout:127.0.0.1:{gcs}"))
        .arg(format!("{}", duration_s - 1.0))
        .arg("deck landing")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the pymavlink ground station (run ci/deps)");
    let (sitl_ok, sitl_out, sitl_err) = output(sitl, Duration::from_secs(90));
    assert!(sitl_ok, "sitl failed:\n{sitl_out}\n{sitl_err}");
    let (_, gcs_out, gcs_err) = output(gcs_py, Duration::from_secs(60));
    let (fly_ok, fly_out, fly_err) = output(fly, Duration::from_secs(60));
    stop.store(true, Ordering::Relaxed);
    let proxy = proxy.map(|p| p.join().unwrap()).unwrap_or_default();
    if let Some(mut r) = router {
        let _ = r.kill();
        let _ = r.wait();
    }
    assert!(fly_ok, "fly failed:\n{fly_out}\n{fly_err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sitl/summary.json")).unwrap())
            .unwrap();
    let gcs: serde_json::Value = serde_json::from_str(gcs_out.lines().last().unwrap_or("{}"))
        .unwrap_or_else(|e| panic!("ground station: {e}\n{gcs_out}\n{gcs_err}"));
    let fly_report: serde_json::Value = serde_json::from_str(&fly_out)
        .unwrap_or_else(|e| panic!("fly report: {e}\n{fly_out}\n{fly_err}"));
    let series = std::fs::read_to_string(dir.join("sitl/timeseries.csv")).unwrap();
    // The flight stack re-run on fly's log gives its estimates and commands bit for bit; so it
    // does on the log cut off at 60 % (as when the process dies), up to its last whole chunk.
    let full_out = replay_succeeds(&fly_log);
    let bytes = std::fs::read(&fly_log).unwrap();
    let cut = fly_log.with_extension("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let cut_out = replay_succeeds(&cut);
    assert!(cut_out.contains("cut off"), "{cut_out}");
    let replay_out = format!("{full_out}{cut_out}");
    Flight {
        summary,
        sitl_out,
        fly_report,
        gcs,
        proxy,
        series,
        replay: replay_out,
    }
}

/// `deckland replay LOG` exits 0; its output.
fn replay_succeeds(log: &Path) -> String {
    let r = Command::new(env!("CARGO_BIN_EXE_deckland"))
        .arg("replay")
        .arg(log)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&r.stdout).into_owned();
    assert!(
        r.status.success(),
        "replay of {}:\n{out}\n{}",
        log.display(),
        String::from_utf8_lossy(&r.stderr)
    );
    out
}

/// Over every stretch where the simulated autopilot held: the largest descent from the
/// stretch's start (the vehicle's NED down coordinate), m; the net change over the stretches
/// longer than a second after the start's (negative: climbed back), m; and the number of
/// stretches.
fn descent_while_holding(series: &str) -> (f64, f64, usize) {
    let mut lines = series.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (t_col, mode, down) = (col("t"), col("cmd_mode"), col("vehicle_d"));
    let (mut worst, mut worst_net, mut stretches) = (0.0f64, f64::NEG_INFINITY, 0);
    let mut start: Option<(f64, f64)> = None;
    let mut last = (0.0, 0.0);
    let close = |start: Option<(f64, f64)>, last: (f64, f64), worst_net: &mut f64| {
        if let Some((t0, d0)) = start
            && t0 > 0.5
            && last.0 - t0 > 1.0
        {
            *worst_net = worst_net.max(last.1 - d0);
        }
    };
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let (t, d): (f64, f64) = (f[t_col].parse().unwrap(), f[down].parse().unwrap());
        if f[mode] == "hold" {
            let (_, d0) = *start.get_or_insert_with(|| {
                stretches += 1;
                (t, d)
            });
            worst = worst.max(d - d0);
            last = (t, d);
        } else {
            close(start.take(), last, &mut worst_net);
        }
    }
    close(start, last, &mut worst_net);
    (worst, worst_net, stretches)
}

/// 5 % loss and 50 ms latency spikes on the autopilot link: the landing is safe.
#[test]
fn fly_lands_safe_against_sitl_through_a_lossy_link() {
    let f = fly_against_sitl("lossy", None, 30.0);
    println!("{}", f.sitl_out);
    println!("replay of fly's log: {}", f.replay);
    println!("proxy: {:?}", f.proxy);
    println!("ground station: {}", f.gcs);
    assert!(f.proxy.dropped > 0 && f.proxy.delayed > 0, "{:?}", f.proxy);
    assert_eq!(f.gcs["enabled"], true, "{}", f.gcs);
    assert_eq!(f.summary["outcome"], "landed", "{}", f.summary);
    assert_eq!(f.summary["safe"], true, "{}", f.summary);
    let est = &f.fly_report["estimator"];
    assert!(
        est["frames_fused"].as_u64().unwrap() > 100,
        "{}",
        f.fly_report
    );
    assert_eq!(f.fly_report["gcs_codec"]["unsigned_rejected"], 0);
    assert!(f.gcs["landing_targets"].as_u64().unwrap() > 10);
    // A command id outside the common dialect is answered unsupported, with its id.
    let acks = f.gcs["acks"].as_array().unwrap();
    assert!(acks.iter().any(|a| a[0] == 42000 && a[1] == 3), "{}", f.gcs);
    assert!(
        f.fly_report["gcs_codec"]["unknown_commands"]
            .as_u64()
            .unwrap()
            >= 1
    );
}

/// Why: `--hover-thrust` (the normalised thrust the autopilot hovers at) is seldom known to
/// better than tens of percent. What: `fly` set 20 % high against the simulated autopilot's
/// (0.6 against 0.5: every newton commanded comes out as 1.2 N): the controller learns the thrust
/// scale in flight and the landing through the lossy link is safe.
#[test]
fn fly_lands_safe_with_the_hover_thrust_20_percent_off() {
    let f = fly_routed(
        "hover-thrust",
        None,
        30.0,
        Route::Lossy,
        &["--hover-thrust", "0.6"],
    );
    println!("{}", f.sitl_out);
    assert_eq!(f.gcs["enabled"], true, "{}", f.gcs);
    assert_eq!(f.summary["outcome"], "landed", "{}", f.summary);
    assert_eq!(f.summary["safe"], true, "{}", f.summary);
}

/// The failsafe held (`held` names how the sitl's output shows it), and the vehicle did not
/// descend while holding beyond braking from its descent rate, then climbed back.
fn assert_held_without_descent(f: &Flight, held: &str) {
    println!("{}", f.sitl_out);
    assert!(
        !f.sitl_out.contains(&format!(" 0 {held}")),
        "no {held}:\n{}",
        f.sitl_out
    );
    let (descent, net, stretches) = descent_while_holding(&f.series);
    println!(
        "hold stretches {stretches}: largest descent while braking {descent:.3} m, \
         net change over the long ones {net:+.3} m"
    );
    assert!(stretches >= 2, "the start and the failsafe");
    assert!(descent < 0.10, "descended {descent} m while holding");
    assert!(net < 0.0, "net descent {net} m over a hold");
}

/// The control actor hangs mid-approach (the setpoint stream stops): the application's
/// watchdog commands the autopilot's hold at once, and nothing descends while it holds.
#[test]
fn a_hung_control_actor_makes_the_watchdog_hold_and_nothing_descends() {
    let plan = "[[faults]]\nat = 3.5\ntarget = \"control\"\nkind = \"hang\"\nduration = 2.0\n";
    let f = fly_against_sitl("hung-control", Some(plan), 14.0);
    assert_held_without_descent(&f, "hold commands");
}

/// The autopilot-link actor hangs (nothing leaves, not even the watchdog's hold): the
/// simulated autopilot's offboard-loss failsafe holds after 0.5 s, and nothing descends.
#[test]
fn a_hung_autopilot_link_trips_the_autopilot_failsafe_and_nothing_descends() {
    let plan =
        "[[faults]]\nat = 3.5\ntarget = \"autopilot-link\"\nkind = \"hang\"\nduration = 2.0\n";
    let f = fly_against_sitl("hung-link", Some(plan), 14.0);
    assert_held_without_descent(&f, "failsafe holds");
}
/// The same landing routed through MAVProxy, an independent MAVLink router, when it installed
/// into the ci/ venv (ci/requirements.txt lists it).
#[test]
fn fly_lands_safe_against_sitl_through_mavproxy() {
    if !mavproxy().exists() {
        println!("MAVProxy is not installed in .venv: skipped");
        return;
    }
    let f = fly_routed("mavproxy", None, 30.0, Route::MavProxy, &[]);
    println!("{}", f.sitl_out);
    assert_eq!(f.gcs["enabled"], true, "{}", f.gcs);
    assert_eq!(f.summary["safe"], true, "{}", f.summary);
}

/// Why: the flight binary for a companion computer must fly without the simulator linked in
/// (issue 17), configured by a file, not a scenario. What: `deckland-fly`, configured by
/// `deckland onboard-config paper-moving`, lands safely against `deckland sitl` through the lossy
/// link with a signed ground station, and its log replays bit for bit.
#[test]
fn the_flight_binary_lands_safe_against_sitl_through_a_lossy_link() {
    let f = fly_routed("flight-binary", None, 30.0, Route::FlightBinary, &[]);
    println!("{}", f.sitl_out);
    assert!(f.proxy.dropped > 0, "{:?}", f.proxy);
    assert_eq!(f.gcs["enabled"], true, "{}", f.gcs);
    assert_eq!(f.summary["outcome"], "landed", "{}", f.summary);
    assert_eq!(f.summary["safe"], true, "{}", f.summary);
    assert_eq!(f.fly_report["gcs_codec"]["unsigned_rejected"], 0);
}
