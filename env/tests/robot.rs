use chase_env::Robot;

#[test]
fn model_loads_with_documented_sizes() {
    let robot = Robot::load_default().expect("robot");
    let m = &robot.model;
    assert_eq!((m.nq(), m.nv(), m.nu()), (28, 27, 21));
    println!("{:?} ngeom {} nbody {} size {} kB", m, m.ngeom(), m.nbody(), m.size_bytes() / 1024);
    println!("{:?}", robot.joint_names);
    println!("{:?}", robot.source_columns);
    println!("{:?}", robot.foot_geoms);
}
