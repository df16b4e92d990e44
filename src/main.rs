fn main() {
    let v = mujoco_sys::version_string();
    println!("{v}");
}
