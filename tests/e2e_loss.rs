//! End to end under 20 % packet loss each way on every link: the shared
//! start is a pre-agreed UTC second that every mission waits for, so lost
//! MISSION_START ACKs (and the re-sends they cause) cannot shift plan time
//! 0 on any vehicle. Asserted from the SITL's ground truth.

mod e2e_common;

use mavdock::bridge::demo::DemoOptions;
use mavdock::config::Config;

#[test]
fn default_fleet_at_20_percent_loss_docks_on_plan_by_ground_truth() {
    let cfg = Config::load(None, None).unwrap();
    let d = e2e_common::fly(
        &cfg,
        DemoOptions {
            loss: 0.2,
            seed: 11,
            ..e2e_common::opts()
        },
    );
    assert_eq!(d.outcome.plan.paths.len(), 16);
    e2e_common::assert_docked_on_plan(&cfg, &d);
    assert_eq!(d.outcome.code, 0, "{}", d.outcome.report.table());
}
