use super::*;
use deckland_flight::types::{ImuSample, MAX_DETECTIONS, MAX_MARKERS, PixelFrame};
use nalgebra::{UnitQuaternion, Vector3};

fn every_kind() -> FaultPlan {
    let f = |at, target, kind| Fault { at, target, kind };
    FaultPlan {
        faults: vec![
            f(5.2, Target::Estimator, FaultKind::Panic {}),
            f(5.0, Target::Vision, FaultKind::Hang { duration: 0.3 }),
            f(
                6.0,
                Target::Control,
                FaultKind::Slow {
                    duration: 1.0,
                    per_message_s: 0.01,
                },
            ),
            f(
                6.5,
                Target::AutopilotLink,
                FaultKind::Drop {
                    duration: 0.5,
                    probability: 0.25,
                },
            ),
            f(
                7.0,
                Target::GroundStationLink,
                FaultKind::Delay {
                    duration: 1.5,
                    by_s: 0.05,
                },
            ),
            f(
                7.5,
                Target::Camera,
                FaultKind::CameraDropout { duration: 0.4 },
            ),
            f(
                8.0,
                Target::Camera,
                FaultKind::Occlusion {
                    duration: 1.0,
                    markers: vec![0, 2],
                },
            ),
            f(
                8.5,
                Target::Camera,
                FaultKind::Spurious {
                    duration: 0.5,
                    per_frame: 2.0,
                },
            ),
            f(9.0, Target::Imu, FaultKind::ImuNan { duration: 0.02 }),
            f(
                9.5,
                Target::Imu,
                FaultKind::ImuSpike {
                    duration: 0.1,
                    magnitude: 4.0,
                },
            ),
        ],
    }
}

fn sample(t: f64) -> ImuSample {
    ImuSample {
        t,
        specific_force: Vector3::new(0.1, -0.2, -9.81),
        gyro: Vector3::new(0.01, 0.02, -0.03),
        attitude: UnitQuaternion::identity(),
    }
}

fn frame(t: f64, n: usize) -> PixelFrame {
    let mut f = PixelFrame {
        t_capture: t,
        seq: 0,
        ..PixelFrame::default()
    };
    for i in 0..n {
        f.points.push([10.0 + i as f64, 20.0]);
    }
    f
}

#[test]
fn toml_round_trip_of_every_kind() {
    let plan = every_kind();
    plan.validate().unwrap();
    let text = toml::to_string(&plan).unwrap();
    let back: FaultPlan = toml::from_str(&text).unwrap();
    assert_eq!(back, plan);
    // Every kind's tag is in the text.
    for f in &plan.faults {
        assert!(
            text.contains(&format!("kind = \"{}\"", f.kind.name())),
            "{text}"
        );
    }
}

#[test]
fn documented_shape_parses() {
    let text = r#"
        [[faults]]
        at = 5
        target = "estimator"
        kind = "panic"

        [[faults]]
        at = 6.0
        target = "ground-station-link"
        kind = "drop"
        duration = 1
        probability = 0.5

        [[faults]]
        at = 7.0
        target = "camera"
        kind = "occlusion"
        duration = 1.0
        markers = [0, 2]
    "#;
    let plan: FaultPlan = toml::from_str(text).unwrap();
    plan.validate().unwrap();
    assert_eq!(plan.faults[0].at, 5.0);
    assert_eq!(plan.faults[0].kind, FaultKind::Panic {});
    assert_eq!(plan.faults[1].target, Target::GroundStationLink);
    assert_eq!(
        plan.faults[1].kind,
        FaultKind::Drop {
            duration: 1.0,
            probability: 0.5
        }
    );
    assert_eq!(
        plan.faults[2].kind,
        FaultKind::Occlusion {
            duration: 1.0,
            markers: vec![0, 2]
        }
    );
    let empty: FaultPlan = toml::from_str("").unwrap();
    assert!(empty.faults.is_empty());
}

#[test]
fn unknown_fields_are_rejected() {
    let base = "[[faults]]\nat = 1.0\ntarget = \"vision\"\nkind = \"hang\"\nduration = 0.1\n";
    toml::from_str::<FaultPlan>(base).unwrap();
    for extra in [
        "colour = 3\n",
        // A field of another kind.
        "probability = 0.5\n",
    ] {
        let e = toml::from_str::<FaultPlan>(&format!("{base}{extra}")).unwrap_err();
        assert!(e.to_string().contains("unknown field"), "{e}");
    }
    // A panic takes no duration.
    let e = toml::from_str::<FaultPlan>(
        "[[faults]]\nat = 1.0\ntarget = \"vision\"\nkind = \"panic\"\nduration = 0.1\n",
    )
    .unwrap_err();
    assert!(e.to_string().contains("unknown field `duration`"), "{e}");
    // Top level.
    let e = toml::from_str::<FaultPlan>("fault = []\n").unwrap_err();
    assert!(e.to_string().contains("unknown field `fault`"), "{e}");
    // Unknown kind and target, missing field.
    for bad in [
        "[[faults]]\nat = 1.0\ntarget = \"vision\"\nkind = \"explode\"\n",
        "[[faults]]\nat = 1.0\ntarget = \"radar\"\nkind = \"panic\"\n",
        "[[faults]]\nat = 1.0\ntarget = \"vision\"\nkind = \"hang\"\n",
    ] {
        assert!(toml::from_str::<FaultPlan>(bad).is_err(), "{bad}");
    }
}

#[test]
fn validation_errors_name_the_fault_and_field() {
    let mut plan = every_kind();
    // An actor kind on a sensor target.
    plan.faults[3].target = Target::Imu;
    let e = plan.validate().unwrap_err();
    assert!(matches!(
        e,
        FaultPlanError::Target {
            index: 3,
            kind: "drop",
            target: Target::Imu,
            ..
        }
    ));
    assert!(e.to_string().starts_with("faults[3].target"), "{e}");

    // A sensor kind on the wrong sensor and on an actor.
    let mut plan = every_kind();
    plan.faults[8].target = Target::Camera;
    assert!(matches!(
        plan.validate(),
        Err(FaultPlanError::Target { index: 8, .. })
    ));
    plan.faults[8].target = Target::ImuSource;
    assert!(matches!(
        plan.validate(),
        Err(FaultPlanError::Target { index: 8, .. })
    ));

    // A negative duration.
    let mut plan = every_kind();
    plan.faults[1].kind = FaultKind::Hang { duration: -0.1 };
    let e = plan.validate().unwrap_err();
    assert!(matches!(
        e,
        FaultPlanError::Value {
            index: 1,
            field: "duration",
            ..
        }
    ));
    assert!(e.to_string().contains("faults[1].duration = -0.1"), "{e}");

    let cases: [(usize, FaultKind, &str); 4] = [
        (
            3,
            FaultKind::Drop {
                duration: 1.0,
                probability: 1.5,
            },
            "probability",
        ),
        (
            7,
            FaultKind::Spurious {
                duration: 1.0,
                per_frame: f64::NAN,
            },
            "per_frame",
        ),
        (
            4,
            FaultKind::Delay {
                duration: f64::INFINITY,
                by_s: 0.1,
            },
            "duration",
        ),
        (
            9,
            FaultKind::ImuSpike {
                duration: 0.1,
                magnitude: -1.0,
            },
            "magnitude",
        ),
    ];
    for (i, kind, field) in cases {
        let mut plan = every_kind();
        plan.faults[i].kind = kind;
        match plan.validate() {
            Err(FaultPlanError::Value {
                index, field: f, ..
            }) => {
                assert_eq!((index, f), (i, field))
            }
            other => panic!("{other:?}"),
        }
    }

    // Start time.
    let mut plan = every_kind();
    plan.faults[0].at = -1.0;
    assert!(matches!(
        plan.validate(),
        Err(FaultPlanError::Value {
            index: 0,
            field: "at",
            ..
        })
    ));
    plan.faults[0].at = f64::NAN;
    assert!(plan.validate().is_err());

    // Markers.
    for markers in [vec![], vec![1, MAX_MARKERS]] {
        let mut plan = every_kind();
        plan.faults[6].kind = FaultKind::Occlusion {
            duration: 1.0,
            markers,
        };
        assert!(matches!(
            plan.validate(),
            Err(FaultPlanError::Markers { index: 6, .. })
        ));
    }
}

#[test]
fn targets() {
    assert_eq!(Target::ALL.len(), Target::COUNT);
    for (i, t) in Target::ALL.into_iter().enumerate() {
        assert_eq!(t.index(), i);
        assert_eq!(t.name().parse::<Target>().unwrap(), t);
        // serde and name() agree.
        let v: toml::Value = toml::Value::try_from(t).unwrap();
        assert_eq!(v.as_str(), Some(t.name()));
        assert_eq!(t.is_actor(), Target::ALL_ACTORS.contains(&t));
    }
    assert!(!Target::Camera.is_actor() && !Target::Imu.is_actor());
    assert!(Target::World.is_actor());
    assert!(matches!(
        "radar".parse::<Target>(),
        Err(FaultPlanError::UnknownTarget(_))
    ));
}

#[test]
fn imu_nan_and_spike() {
    let plan = every_kind();
    let mut sf = SensorFaults::new(&plan, 7);
    // Outside every window: untouched.
    let mut s = sample(1.0);
    sf.apply_imu(&mut s);
    assert_eq!(s, sample(1.0));
    // NaN window [9.0, 9.02).
    let mut s = sample(9.01);
    sf.apply_imu(&mut s);
    assert!(s.specific_force.iter().all(|v| v.is_nan()));
    assert!(!s.is_finite());
    assert_eq!(s.gyro, sample(9.01).gyro);
    let mut s = sample(9.02);
    sf.apply_imu(&mut s);
    assert!(s.is_finite());
    // Spike window [9.5, 9.6): ±4 on every axis.
    let mut signs = [0i32; 2];
    for k in 0..20 {
        let t = 9.5 + 0.004 * k as f64;
        let clean = sample(t);
        let mut s = clean;
        sf.apply_imu(&mut s);
        for i in 0..3 {
            for d in [
                s.specific_force[i] - clean.specific_force[i],
                s.gyro[i] - clean.gyro[i],
            ] {
                assert!((d.abs() - 4.0).abs() < 1e-12, "{d}");
                signs[usize::from(d > 0.0)] += 1;
            }
        }
        assert_eq!(s.attitude, clean.attitude);
    }
    // Both signs occur.
    assert!(signs[0] > 20 && signs[1] > 20, "{signs:?}");
    let st = sf.stats();
    assert_eq!(st.imu_nan_samples, 1);
    assert_eq!(st.imu_spike_samples, 20);
}

#[test]
fn dropout_occlusion_and_spurious() {
    let plan = every_kind();
    let mut sf = SensorFaults::new(&plan, 3);
    let size = (640, 480);
    // Nominal frame untouched.
    let mut f = frame(1.0, 4);
    sf.apply_frame(1.0, &mut f, size);
    assert_eq!(f, frame(1.0, 4));
    // Dropout [7.5, 7.9): empty.
    assert!(sf.camera_dropout_at(7.6));
    let mut f = frame(7.6, 4);
    sf.apply_frame(7.6, &mut f, size);
    assert!(f.points.is_empty());
    assert_eq!(sf.stats().dropout_frames, 1);
    assert_eq!(sf.stats().dropout_points, 4);
    // Occlusion [8.0, 9.0) of markers 0 and 2.
    assert_eq!(sf.occluded_mask(7.99), 0);
    assert_eq!(sf.occluded_mask(8.0), 0b101);
    assert_eq!(sf.occluded_markers(8.5).collect::<Vec<_>>(), vec![0, 2]);
    assert_eq!(sf.occluded_markers(9.0).count(), 0);
    let mut f = frame(8.2, 2);
    sf.apply_frame(8.2, &mut f, size);
    assert_eq!(f, frame(8.2, 2));
    assert_eq!(sf.stats().occluded_frames, 1);
    // Spurious [8.5, 9.0), mean 2 per frame: inside the image, Poisson mean.
    let frames = 2000;
    let mut added = 0;
    for k in 0..frames {
        let t = 8.5 + 0.4 * k as f64 / frames as f64;
        let mut f = frame(t, 3);
        sf.apply_frame(t, &mut f, size);
        assert!(f.points.len() >= 3);
        added += f.points.len() - 3;
        for p in &f.points {
            assert!(p[0] >= 0.0 && p[0] <= 639.0 && p[1] >= 0.0 && p[1] <= 479.0);
        }
        // The original points are all still there.
        for p in &frame(t, 3).points {
            assert!(f.points.contains(p));
        }
    }
    let mean = added as f64 / frames as f64;
    assert!((mean - 2.0).abs() < 0.15, "{mean}");
    assert_eq!(sf.stats().spurious_points, added as u64);
    assert_eq!(sf.stats().spurious_truncated, 0);
}

#[test]
fn spurious_never_exceeds_capacity() {
    let plan = FaultPlan {
        faults: vec![Fault {
            at: 0.0,
            target: Target::Camera,
            kind: FaultKind::Spurious {
                duration: 10.0,
                per_frame: 50.0,
            },
        }],
    };
    plan.validate().unwrap();
    let mut sf = SensorFaults::new(&plan, 1);
    for (k, n) in [0, 5, MAX_DETECTIONS - 1, MAX_DETECTIONS]
        .into_iter()
        .enumerate()
    {
        let mut f = frame(k as f64, n);
        sf.apply_frame(k as f64, &mut f, (64, 48));
        assert_eq!(f.points.len(), MAX_DETECTIONS);
    }
    let st = sf.stats();
    assert!(st.spurious_truncated > 0);
    assert_eq!(
        st.spurious_points,
        (MAX_DETECTIONS * 4 - (5 + MAX_DETECTIONS - 1 + MAX_DETECTIONS)) as u64
    );
}

#[test]
fn sensor_faults_are_deterministic_per_seed_and_stream() {
    let plan = every_kind();
    let run = |seed, interleave: bool| {
        let mut sf = SensorFaults::new(&plan, seed);
        let mut out = Vec::new();
        for k in 0..200 {
            let t = 8.5 + 0.005 * k as f64;
            if interleave {
                let mut s = sample(t + 1.0);
                sf.apply_imu(&mut s);
            }
            let mut f = frame(t, 3);
            sf.apply_frame(t, &mut f, (640, 480));
            out.push(f);
        }
        out
    };
    assert_eq!(run(5, false), run(5, false));
    // IMU calls do not shift the camera's random stream.
    assert_eq!(run(5, false), run(5, true));
    assert_ne!(run(5, false), run(6, false));
}

#[test]
fn random_plans_are_valid_and_deterministic() {
    let cfg = RandomFaultConfig::default();
    cfg.validate().unwrap();
    let mut kinds = std::collections::BTreeMap::<&str, usize>::new();
    for seed in 0..2000 {
        let plan = random_plan(seed, &cfg);
        plan.validate().unwrap();
        assert_eq!(plan, random_plan(seed, &cfg));
        assert!((1..=3).contains(&plan.faults.len()));
        for f in &plan.faults {
            assert!((4.0..=10.0).contains(&f.at));
            assert!(f.target != Target::World);
            *kinds.entry(f.kind.name()).or_default() += 1;
            match f.kind {
                FaultKind::Hang { duration } => assert!(duration <= 0.3),
                FaultKind::CameraDropout { duration } => assert!(duration <= 0.5),
                _ => {}
            }
        }
        assert!(plan.faults.windows(2).all(|w| w[0].at <= w[1].at));
    }
    assert_ne!(random_plan(1, &cfg), random_plan(2, &cfg));
    // Every kind occurs, panics most.
    assert_eq!(kinds.len(), 10, "{kinds:?}");
    let panics = kinds["panic"];
    assert!(kinds.values().all(|&n| n <= panics), "{kinds:?}");
    // Plans survive a TOML round trip.
    let plan = random_plan(42, &cfg);
    let back: FaultPlan = toml::from_str(&toml::to_string(&plan).unwrap()).unwrap();
    assert_eq!(back, plan);
}

#[test]
fn random_plan_respects_the_config() {
    let actors_only = RandomFaultConfig {
        include_sensor_faults: false,
        actor_targets: vec![Target::Estimator],
        min_faults: 3,
        ..RandomFaultConfig::default()
    };
    actors_only.validate().unwrap();
    for seed in 0..200 {
        let plan = random_plan(seed, &actors_only);
        assert_eq!(plan.faults.len(), 3);
        assert!(plan.faults.iter().all(|f| f.target == Target::Estimator));
    }
    let sensors_only = RandomFaultConfig {
        actor_targets: vec![],
        ..RandomFaultConfig::default()
    };
    for seed in 0..200 {
        let plan = random_plan(seed, &sensors_only);
        plan.validate().unwrap();
        assert!(plan.faults.iter().all(|f| !f.target.is_actor()));
        for f in &plan.faults {
            if let FaultKind::Occlusion { markers, .. } = &f.kind {
                assert!(!markers.is_empty() && markers.len() < 4);
                assert!(markers.iter().all(|&m| m < 4));
            }
        }
    }
    let nothing = RandomFaultConfig {
        actor_targets: vec![],
        include_sensor_faults: false,
        ..RandomFaultConfig::default()
    };
    assert!(random_plan(1, &nothing).faults.is_empty());
    // Bad configs are reported, and random_plan does not panic on them.
    let bad = [
        RandomFaultConfig {
            window: [10.0, 4.0],
            ..RandomFaultConfig::default()
        },
        RandomFaultConfig {
            min_faults: 4,
            ..RandomFaultConfig::default()
        },
        RandomFaultConfig {
            hang_max_s: f64::NAN,
            ..RandomFaultConfig::default()
        },
        RandomFaultConfig {
            actor_targets: vec![Target::Camera],
            ..RandomFaultConfig::default()
        },
        RandomFaultConfig {
            marker_count: 0,
            ..RandomFaultConfig::default()
        },
    ];
    for cfg in bad {
        assert!(
            matches!(cfg.validate(), Err(FaultPlanError::Config { .. })),
            "{cfg:?}"
        );
        for seed in 0..20 {
            let _ = random_plan(seed, &cfg);
        }
    }
}

#[test]
fn random_config_from_toml() {
    let cfg: RandomFaultConfig =
        toml::from_str("window = [2.0, 6.0]\nmax_faults = 1\nactor_targets = [\"vision\"]\n")
            .unwrap();
    assert_eq!(cfg.window, [2.0, 6.0]);
    assert_eq!(cfg.actor_targets, vec![Target::Vision]);
    assert_eq!(cfg.hang_max_s, 0.3);
    assert!(toml::from_str::<RandomFaultConfig>("hang_max = 1.0\n").is_err());
}
