//! Render cost of the G1 (visual meshes kept) on this machine's GL, per option:
//! `cargo run --release -p chase-env --example render_bench`.
use chase_env::{Robot, RobotConfig};
use mujoco_sys::{Camera, Data, RenderOptions, Renderer};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut config = RobotConfig::load(&RobotConfig::default_path())?;
    config.strip_visual_meshes = false;
    let t = Instant::now();
    let robot = Robot::build(config)?;
    println!("render model built in {:.2} s", t.elapsed().as_secs_f64());
    let mut data = Data::new(&robot.model);
    data.qpos_mut().copy_from_slice(&robot.default_qpos);
    data.forward(&robot.model);
    let cam = Camera::Tracking {
        body: robot.pelvis_body,
        distance: 2.8,
        azimuth: 60.0,
        elevation: -12.0,
    };
    let grid = chase_env::video::floor_grid(0.0, 0.0, 8.0);
    for (label, opts) in [
        ("default (shadow 1024, key light)", RenderOptions::default()),
        (
            "shadow 512",
            RenderOptions {
                shadow_size: 512,
                ..Default::default()
            },
        ),
        (
            "shadow 2048",
            RenderOptions {
                shadow_size: 2048,
                ..Default::default()
            },
        ),
        (
            "no key light",
            RenderOptions {
                key_light: false,
                ..Default::default()
            },
        ),
        (
            "key light, no shadows",
            RenderOptions {
                shadows: false,
                ..Default::default()
            },
        ),
        (
            "4x MSAA",
            RenderOptions {
                samples: 4,
                ..Default::default()
            },
        ),
    ] {
        let mut r = Renderer::new(&robot.model, opts)?;
        r.render(&robot.model, &mut data, &cam, &grid)?;
        let n = 10;
        let t = Instant::now();
        for _ in 0..n {
            r.render(&robot.model, &mut data, &cam, &grid)?;
        }
        println!(
            "{label}: {:.1} ms/frame",
            1e3 * t.elapsed().as_secs_f64() / n as f64
        );
        if let Some(dir) = std::env::var_os("RENDER_BENCH_PNG") {
            let (f, _) = r.render(&robot.model, &mut data, &cam, &grid)?;
            let path = std::path::Path::new(&dir).join(format!("{}.png", label.replace(' ', "_")));
            let file = std::io::BufWriter::new(std::fs::File::create(path)?);
            let mut enc = png::Encoder::new(file, f.width as u32, f.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.write_header()?.write_image_data(&f.rgb)?;
        }
    }
    Ok(())
}
