//! PWM: what the motor drive writes into the fake tree.

use dimu_drivers::DriverError;
use dimu_drivers::fake::FakeTree;
use dimu_drivers::pwm::{Direction, MotorDrive, MotorDriveConfig, Polarity, PwmChip};

fn setup() -> (tempfile::TempDir, FakeTree) {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    (tmp, tree)
}

#[test]
fn motor_drive_with_direction_gpio() {
    let (_tmp, tree) = setup();
    let fake = tree.add_pwm_chip(2, &[1]).unwrap();
    let dir_gpio = tree.add_gpio(17).unwrap();
    let chip = PwmChip::open(tree.sys_root(), 0).unwrap();
    assert_eq!(chip.npwm().unwrap(), 2);
    let ch = chip.export(1).unwrap();
    // Pre-created: export not written.
    assert_eq!(
        std::fs::read_to_string(fake.dir.join("export")).unwrap(),
        ""
    );
    let config = MotorDriveConfig {
        period_ns: 50_000, // 20 kHz
        max_command: 20.0, // rad/s^2 at full duty
        direction: Direction::Gpio(dir_gpio.clone()),
    };
    let mut drive = MotorDrive::new(ch, config).unwrap();
    assert_eq!(fake.attr(1, "period").unwrap(), "50000");
    assert_eq!(fake.attr(1, "duty_cycle").unwrap(), "0");
    assert_eq!(fake.attr(1, "polarity").unwrap(), "normal");
    assert_eq!(fake.attr(1, "enable").unwrap(), "1");
    let gpio = || dimu_drivers::fake::read_trimmed(&dir_gpio).unwrap();
    assert_eq!(gpio(), "0");

    // 5 of 20 rad/s^2: a quarter of 50000 ns.
    let o = drive.command(5.0).unwrap();
    assert_eq!((o.duty_ns, o.negative, o.clamped), (12_500, false, false));
    assert_eq!(fake.attr(1, "duty_cycle").unwrap(), "12500");
    // -8 of 20: 0.4 * 50000 = 20000 ns, direction 1.
    let o = drive.command(-8.0).unwrap();
    assert_eq!((o.duty_ns, o.negative, o.clamped), (20_000, true, false));
    assert_eq!(fake.attr(1, "duty_cycle").unwrap(), "20000");
    assert_eq!(gpio(), "1");
    // Zero keeps the direction.
    drive.command(0.0).unwrap();
    assert_eq!(
        (fake.attr(1, "duty_cycle").unwrap(), gpio()),
        ("0".into(), "1".into())
    );
    // Beyond the limit: clamped to the full period.
    let o = drive.command(35.0).unwrap();
    assert_eq!(
        (o.duty_ns, o.clamped, o.applied_command),
        (50_000, true, 20.0)
    );
    assert_eq!(fake.attr(1, "duty_cycle").unwrap(), "50000");
    assert_eq!(gpio(), "0");
    // A NaN is refused and nothing changes.
    assert!(matches!(
        drive.command(f64::NAN),
        Err(DriverError::InvalidArgument(_))
    ));
    assert_eq!(fake.attr(1, "duty_cycle").unwrap(), "50000");
    drop(drive);
    assert_eq!(fake.attr(1, "duty_cycle").unwrap(), "0", "disabled on drop");
    assert_eq!(fake.attr(1, "enable").unwrap(), "0", "disabled on drop");
}

#[test]
fn motor_drive_sign_via_polarity() {
    let (_tmp, tree) = setup();
    let fake = tree.add_pwm_chip(1, &[0]).unwrap();
    let ch = PwmChip::open(tree.sys_root(), 0)
        .unwrap()
        .export(0)
        .unwrap();
    let config = MotorDriveConfig {
        period_ns: 1_000_000,
        max_command: 4.0,
        direction: Direction::Polarity,
    };
    let mut drive = MotorDrive::new(ch.clone(), config).unwrap();
    // -1 of 4: 250000 ns, polarity inversed, still enabled.
    drive.command(-1.0).unwrap();
    assert_eq!(fake.attr(0, "polarity").unwrap(), "inversed");
    assert_eq!(fake.attr(0, "duty_cycle").unwrap(), "250000");
    assert_eq!(fake.attr(0, "enable").unwrap(), "1");
    assert_eq!(ch.polarity().unwrap(), Polarity::Inversed);
    drive.command(3.0).unwrap();
    assert_eq!(fake.attr(0, "polarity").unwrap(), "normal");
    assert_eq!(fake.attr(0, "duty_cycle").unwrap(), "750000");
    drive.disable().unwrap();
    assert_eq!(fake.attr(0, "enable").unwrap(), "0");
    assert!(
        drive.command(1.0).is_err(),
        "disabled drive refuses commands"
    );
    drive.enable().unwrap();
    assert_eq!(fake.attr(0, "enable").unwrap(), "1");
}

#[test]
fn export_is_written_when_the_channel_is_absent() {
    let (_tmp, tree) = setup();
    let fake = tree.add_pwm_chip(2, &[]).unwrap();
    let chip = PwmChip::open(tree.sys_root(), 0).unwrap();
    // A fake tree cannot create pwm1/, so export reports it missing after writing.
    let err = chip.export(1).unwrap_err();
    assert!(matches!(err, DriverError::ChannelNotFound { .. }), "{err}");
    assert_eq!(
        std::fs::read_to_string(fake.dir.join("export")).unwrap(),
        "1"
    );
    // Beyond npwm: refused without writing.
    let err = chip.export(2).unwrap_err();
    assert!(err.to_string().contains("pwm0, pwm1"), "{err}");
    assert!(PwmChip::open(tree.sys_root(), 3).is_err());
}

#[test]
fn bad_config_is_refused() {
    let (_tmp, tree) = setup();
    tree.add_pwm_chip(1, &[0]).unwrap();
    let ch = PwmChip::open(tree.sys_root(), 0)
        .unwrap()
        .export(0)
        .unwrap();
    let config = MotorDriveConfig {
        period_ns: 0,
        max_command: 1.0,
        direction: Direction::Polarity,
    };
    assert!(MotorDrive::new(ch, config).is_err());
}
