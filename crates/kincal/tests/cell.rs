use kincal::plan::*;
use kincal::samples::{paper_fixture, puma560};

#[test]
fn explore() {
    let fixture = paper_fixture();
    let scan: Vec<(f64, f64)> = std::env::var("SCAN")
        .unwrap_or("-500,0".into())
        .split(';')
        .map(|s| {
            let v: Vec<f64> = s.split(',').map(|x| x.parse().unwrap()).collect();
            (v[0], v[1])
        })
        .collect();
    let lon: Vec<f64> = std::env::var("LON")
        .unwrap_or("90,270,13".into())
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let lat: Vec<f64> = std::env::var("LAT")
        .unwrap_or("12,72,7".into())
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let verbose = std::env::var("V").is_ok();
    for (x, z) in scan {
        let mut model = puma560();
        let ix = model.find_param("L1.x").unwrap();
        let iz = model.find_param("L1.z").unwrap();
        model.set_param(model.kind(ix), x);
        model.set_param(model.kind(iz), z);
        for bar in [0, 1] {
            let opts = PlanOptions {
                bar,
                longitudes_deg: linspace(lon[0], lon[1], lon[2] as usize),
                latitudes_deg: linspace(lat[0], lat[1], lat[2] as usize),
                ..Default::default()
            };
            let t = std::time::Instant::now();
            let (plan, report) = plan_shells(&model, &fixture, &opts).unwrap();
            println!(
                "x {x} z {z} bar {bar}: {:?} data {} via {} rejected {:?}",
                t.elapsed(),
                plan.n_data(),
                plan.n_via(),
                report.rejected
            );
            if verbose {
                for p in &report.pairings {
                    println!(
                        "  {} {} planned {} via {} rej {:?} minm {:.3} dev {:.2}",
                        p.chuck,
                        p.sphere,
                        p.planned,
                        p.via_points,
                        p.rejected,
                        p.min_manipulability,
                        p.max_bar_deviation_mm
                    );
                }
            }
        }
    }
}

#[test]
fn diag() {
    use kincal::ik::*;
    use kincal::kinematics::*;
    use nalgebra::Vector3;
    let fixture = paper_fixture();
    let mut model = puma560();
    let v: Vec<f64> = std::env::var("PL")
        .unwrap_or("-800,-200".into())
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let ix = model.find_param("L1.x").unwrap();
    let iz = model.find_param("L1.z").unwrap();
    model.set_param(model.kind(ix), v[0]);
    model.set_param(model.kind(iz), v[1]);
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    forward_kinematics(&chain, &mut ws, &[0.0; 6]);
    for j in 0..6 {
        println!(
            "q=0 joint {j} origin {:?} axis {:?}",
            ws.joint_origin_world_mm(j).as_slice(),
            ws.joint_axis_world(j).as_slice()
        );
    }
    println!(
        "endpoint {:?}",
        ws.world_from_endpoint().translation_mm.as_slice()
    );
    let opts = IkOptions {
        random_restarts: 30,
        ..Default::default()
    };
    let r = 460.0;
    for lat in [12.0, 32.0, 52.0, 72.0] {
        let mut line = format!("lat {lat}:");
        for lon in [90.0, 120.0, 150.0, 180.0, 210.0, 240.0, 270.0] {
            let (sl, cl) = (lat * DEG).sin_cos();
            let (so, co) = (lon * DEG as f64).sin_cos();
            let dir = Vector3::new(cl * co, cl * so, sl);
            let t = dir * r;
            let mut s = String::new();
            for goal in [
                OrientationGoal::Free,
                OrientationGoal::AxisWithin {
                    axis_endpoint: Vector3::z(),
                    direction_world: -dir,
                    cone_deg: 60.0,
                },
                OrientationGoal::AxisWithin {
                    axis_endpoint: Vector3::z(),
                    direction_world: -dir,
                    cone_deg: 1.0,
                },
            ] {
                let target = IkTarget {
                    point_endpoint_mm: fixture.spheres_mm[0],
                    target_world_mm: t,
                    orientation: goal,
                };
                let ok = solve_ik(
                    &model,
                    &chain,
                    &mut ws,
                    &target,
                    &[&[0.0, 90.0, -90.0, 30.0, 45.0, 0.0]],
                    &opts,
                );
                s.push(if ok.is_ok() { 'Y' } else { '.' });
            }
            line += &format!(" {lon}:{s}");
        }
        println!("{line}");
    }
}

#[test]
fn diag2() {
    use kincal::kinematics::*;
    let model = puma560();
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    for q in [
        [0.0, -90.0, 90.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 30.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 30.0, 0.0, 0.0, 0.0],
        [0.0, -90.0, 0.0, 0.0, 0.0, 0.0],
    ] {
        forward_kinematics(&chain, &mut ws, &q);
        println!(
            "q {:?}: shoulder {:?} elbow {:?} wrist {:?}",
            q,
            ws.joint_origin_world_mm(1).as_slice(),
            ws.joint_origin_world_mm(2).as_slice(),
            ws.joint_origin_world_mm(4).as_slice()
        );
    }
}
