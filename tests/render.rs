//! The render and povray nodes through the CLI: frames, contact sheet,
//! preview, and a POV-Ray scene that POV-Ray renders.

use std::path::Path;
use std::process::Command;

use crate::support::*;

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&b[1..4], b"PNG", "{} is not a PNG", path.display());
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

/// A small, quick run of the demo graph.
fn small_run(out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "run",
        "graphs/render_spiked_plate.yaml",
        "--quiet",
        "--duration",
        "0.5",
        "--set",
        "plate.resolution=60",
        "--set",
        "frames.width=80",
        "--set",
        "frames.height=60",
        "--set",
        "frames.samples=1",
        "--set",
        "scenes.width=80",
        "--set",
        "scenes.height=60",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run_ff(&args)
}

#[test]
fn render_run_writes_frames_contact_sheet_and_preview() {
    let dir = tempdir();
    // The contact sheet goes into folders that do not exist yet: they are created.
    let o = small_run(
        dir.path(),
        &[
            "--set",
            "scenes.render=never",
            "--set",
            "frames.contact_sheet=sheets/run/contact_sheet.png",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    // every: 0.1s over 0.5 s of simulation: t = 0, 0.1, ..., 0.4.
    for k in 1..=5 {
        let f = dir.path().join(format!("frames/frame_{k:04}.png"));
        assert_eq!(png_size(&f), (80, 60), "{}", f.display());
    }
    assert!(!dir.path().join("frames/frame_0006.png").exists());
    // 5 frames on a 4-column sheet: two rows of 80-pixel thumbnails.
    let (w, h) = png_size(&dir.path().join("sheets/run/contact_sheet.png"));
    assert!(w > 4 * 80 && h > 2 * 60, "sheet {w}x{h}");
    let gif = std::fs::read(dir.path().join("preview.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    if Command::new("ffmpeg").arg("-version").output().is_ok() {
        let mp4 = std::fs::read(dir.path().join("preview.mp4")).expect("ffmpeg is here: an MP4");
        assert_eq!(&mp4[4..8], b"ftyp");
    }
    // The spikes rise between the first and the last frame.
    let first = std::fs::read(dir.path().join("frames/frame_0001.png")).unwrap();
    let last = std::fs::read(dir.path().join("frames/frame_0005.png")).unwrap();
    assert_ne!(first, last);
    let pov = std::fs::read_to_string(dir.path().join("povray/frame_0001.pov")).unwrap();
    assert!(pov.contains("mesh2") && pov.contains("normal_vectors"));
}

#[test]
fn render_refuses_an_output_path_outside_the_run_directory() {
    let dir = tempdir();
    let o = small_run(dir.path(), &["--set", "frames.dir=../elsewhere"]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(
        t.contains("frames")
            && t.contains("../elsewhere")
            && t.contains("render_spiked_plate.yaml"),
        "{t}"
    );
}

/// POV-Ray on the PATH, installing the Debian package when we are root
/// and apt-get exists. `None` when it cannot be had.
fn povray() -> Option<String> {
    let found = || {
        Command::new("povray")
            .arg("--version")
            .output()
            .is_ok()
            .then(|| "povray".to_string())
    };
    if let Some(p) = found() {
        return Some(p);
    }
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    let apt = Command::new("apt-get").arg("--version").output().is_ok();
    if root && apt {
        let install = || {
            Command::new("apt-get")
                .args(["install", "-y", "-qq", "povray"])
                .env("DEBIAN_FRONTEND", "noninteractive")
                .status()
                .is_ok_and(|s| s.success())
        };
        if !install() {
            let _ = Command::new("apt-get").args(["update", "-qq"]).status();
            install();
        }
    }
    found()
}

#[test]
fn povray_scene_renders_to_the_requested_size() {
    if povray().is_none() {
        let msg =
            "povray is not installed and could not be installed: the .pov scene was NOT rendered";
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("{msg} (CI=true requires it)");
        }
        eprintln!("{msg}");
        return;
    }
    let dir = tempdir();
    let o = small_run(
        dir.path(),
        &[
            "--set",
            "scenes.render=always",
            "--set",
            "frames.preview=''",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let png = dir.path().join("povray/frame_0001.png");
    assert_eq!(png_size(&png), (80, 60));
}

#[test]
fn povray_always_without_povray_is_refused_naming_the_parameter() {
    let dir = tempdir();
    // A PATH where no povray can be found.
    let o = ferroflow()
        .env("PATH", dir.path())
        .args([
            "run",
            "graphs/render_spiked_plate.yaml",
            "--quiet",
            "--steps",
            "1",
        ])
        .args(["--set", "scenes.render=always", "--out"])
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert!(!o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("node `scenes`") && t.contains("`always` needs povray on the PATH"),
        "{t}"
    );
}
