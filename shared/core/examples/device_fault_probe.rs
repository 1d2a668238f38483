//! Every device fault, with and without the spare: prints the attitude error and the
//! health events (a quick look; `dimu campaign --devices` is the table).
use dimu_core::devices::faults::*;
use dimu_core::offline::OfflineRun;
use dimu_core::scenario::Scenario;
fn main() {
    let base = Scenario::load(None, &["run.duration_s=20".into()]).unwrap();
    let mut cases: Vec<Option<DeviceFaultSpec>> = vec![None];
    for part in FaultedPart::ALL {
        for &k in part.kinds() {
            cases.push(Some(DeviceFaultSpec::new(part, k, 8.0, 2.0)));
        }
    }
    for case in cases {
        let mut line = format!("{:26}", case.as_ref().map_or("clean".into(), |c| c.label()));
        for redundancy in [false, true] {
            let mut s = base.clone();
            s.filter.redundancy = redundancy;
            if let Some(c) = &case {
                schedule_device_fault(&mut s, c);
            }
            let mut run = OfflineRun::new(&s);
            let mut end = 0.0;
            while let Some(v) = run.next_step() {
                end = v.attitude.compensated_error_rad;
            }
            line += &format!(" {:8.2}", end * 1e3);
            if let Some(spare) = run.spare() {
                for e in spare.events().iter().take(4) {
                    line += &format!(" | {:.2} {}", e.time_s, e.describe());
                }
            }
        }
        println!("{line}");
    }
}
