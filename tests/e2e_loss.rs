//! End to end under 20 % packet loss each way on every link: the shared
//! start is a pre-agreed UTC second that every mission waits for, so lost
//! MISSION_START ACKs (and the re-sends they cause) cannot shift plan time
//! 0 on any vehicle. Asserted from the SITL's ground truth.

mod e2e_common;

use mavdock::bridge::RunOptions;
use mavdock::bridge::demo::{DemoOptions, demo};
use mavdock::config::Config;

#[test]
fn default_fleet_at_20_percent_loss_docks_on_plan_by_ground_truth() {
    let cfg = Config::load(None, None).unwrap();
    let opts = DemoOptions {
        speedup: 10.0,
        truth_hz: 50.0,
        loss: 0.2,
        seed: 11,
        ..DemoOptions::default()
    };
    let _one_at_a_time = e2e_common::exclusive_flight();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let began = std::time::Instant::now();
    let d = rt
        .block_on(demo(&cfg, &opts, &RunOptions::default(), None))
        .expect("demo runs");
    eprintln!("flight took {:.1} s wall", began.elapsed().as_secs_f64());
    assert_eq!(d.outcome.plan.paths.len(), 16);
    e2e_common::assert_docked_on_plan(&cfg, &d);
    assert_eq!(d.outcome.code, 0, "{}", d.outcome.report.table());
}
