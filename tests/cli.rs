//! The `phitrace` command line: outputs that parse, and clear errors with no
//! files left behind for bad input.

use phitrace::output::read_exr;
use std::path::Path;
use std::process::{Command, Output};

fn phitrace(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phitrace")).args(args).output().expect("phitrace runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn entries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect()
}

#[test]
fn render_writes_a_linear_exr_a_png_and_stats() {
    let dir = tempfile::tempdir().unwrap();
    let exr = dir.path().join("cornell.exr");
    let stats = dir.path().join("stats.json");
    let o = phitrace(&[
        "render",
        "builtin:cornell",
        "--res",
        "48x32",
        "--samples",
        "4",
        "--device",
        "omp:2",
        "--tile",
        "16",
        "-o",
        exr.to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("Msamples/s"), "summary missing: {}", stderr(&o));
    let (w, h, px) = read_exr(&exr).unwrap();
    assert_eq!((w, h, px.len()), (48, 32, 48 * 32));
    assert!(px.iter().all(|p| p.iter().all(|c| c.is_finite()) && p[3] == 1.0));
    assert!(px.iter().any(|p| p[0] > 0.0));
    let json = std::fs::read_to_string(&stats).unwrap();
    for key in [
        "\"msamples_per_second\"",
        "\"bvh_seconds\"",
        "\"arena_bytes\"",
        "\"devices\"",
        "\"paper_name\": \"OMP2\"",
        "\"samples\": 6144",
    ] {
        assert!(json.contains(key), "{key} missing from {json}");
    }

    // The PNG preview of the same render.
    let png_path = dir.path().join("cornell.png");
    let o = phitrace(&[
        "render",
        "builtin:cornell",
        "--res",
        "48x32",
        "--samples",
        "4",
        "-q",
        "-o",
        png_path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png_path).unwrap()));
    let reader = decoder.read_info().unwrap();
    assert_eq!((reader.info().width, reader.info().height), (48, 32));
    let mut names = entries(dir.path());
    names.sort();
    assert_eq!(names, ["cornell.exr", "cornell.png", "stats.json"], "no temporary files remain");
}

#[test]
fn exr_matches_the_library_render_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let exr = dir.path().join("f.exr");
    let o = phitrace(&[
        "render",
        "builtin:furnace",
        "--res",
        "16x16",
        "--samples",
        "3",
        "--bounces",
        "2",
        "--device",
        "cpu:2",
        "-q",
        "-o",
        exr.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (_, _, px) = read_exr(&exr).unwrap();
    // The command line gives the arena its sample count (3: a 1 x 3 pattern).
    let s = phitrace::build::KernelSettings {
        width: 16,
        height: 16,
        max_bounces: 2,
        pixel_samples: 3,
        ..Default::default()
    };
    let session = phitrace::session::Session::new(&phitrace::builtin::furnace(), &s).unwrap();
    let opts = phitrace::render::RenderOptions {
        tile: (5, 5),
        subtile: (2, 2),
        passes: 3,
        pin: phitrace::render::Pin::Off,
        ..phitrace::render::RenderOptions::new("omp:1".parse().unwrap(), 3)
    };
    let film = session.film(&opts).unwrap();
    assert_eq!(film.to_rgba(), px);
}

/// `--arithmetic` picks the triangle test's arithmetic: `separate` and
/// `fused` render different bits (the products round differently), and
/// each is the library's render of an arena with that arithmetic; `auto`
/// is whichever this CPU does fast.
#[test]
fn arithmetic_option_picks_the_triangle_tests() {
    let dir = tempfile::tempdir().unwrap();
    let render = |arithmetic: &str| {
        let exr = dir.path().join(format!("{arithmetic}.exr"));
        let args = ["render", "builtin:cornell", "--res", "24x24", "--samples", "4", "--device", "cpu:1", "-q"];
        let o = phitrace(&[&args[..], &["--arithmetic", arithmetic, "-o", exr.to_str().unwrap()]].concat());
        assert!(o.status.success(), "{}", stderr(&o));
        read_exr(&exr).unwrap().2
    };
    let (separate, fused, auto) = (render("separate"), render("fused"), render("auto"));
    assert!(separate != fused, "fused and separate triangle tests rendered the same bits");
    let fast = if phitrace_shared::kernel::Isa::best().has_fma() { &fused } else { &separate };
    assert!(&auto == fast, "auto is not the arithmetic this CPU does fast");
    for (arithmetic, image) in [
        (phitrace::build::TriangleArithmetic::Separate, &separate),
        (phitrace::build::TriangleArithmetic::Fused, &fused),
    ] {
        // The command line gives the arena its sample count (4: a 2 x 2 pattern).
        let s = phitrace::build::KernelSettings {
            width: 24,
            height: 24,
            arithmetic,
            pixel_samples: 4,
            ..Default::default()
        };
        let session = phitrace::session::Session::new(&phitrace::builtin::cornell(), &s).unwrap();
        assert_eq!(
            session.view().integrator[0].fused_triangle_test,
            u32::from(arithmetic == phitrace::build::TriangleArithmetic::Fused)
        );
        let opts = phitrace::render::RenderOptions {
            pin: phitrace::render::Pin::Off,
            ..phitrace::render::RenderOptions::new("omp:1".parse().unwrap(), 4)
        };
        let film = session.film(&opts).unwrap();
        assert!(&film.to_rgba() == image, "{arithmetic:?}: the command line's image is not the library's");
    }
    let o = phitrace(&["info", "builtin:cornell", "--arithmetic", "separate"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("arithmetic triangle tests with separate multiplications"));
    // A scene file's setting applies unless the command line gives one.
    let toml = dir.path().join("scene.toml");
    let info = |extra: &[&str]| {
        let o = phitrace(&[&["info", toml.to_str().unwrap()][..], extra].concat());
        (o.status.success(), String::from_utf8_lossy(&o.stdout).into_owned(), stderr(&o))
    };
    std::fs::write(&toml, "model = \"builtin:cornell\"\n[render]\narithmetic = \"separate\"\n").unwrap();
    let (ok, out, err) = info(&[]);
    assert!(ok && out.contains("with separate multiplications"), "{out}{err}");
    let (ok, out, err) = info(&["--arithmetic", "fused"]);
    assert!(ok && out.contains("with fused multiply-adds"), "{out}{err}");
    std::fs::write(&toml, "model = \"builtin:cornell\"\n[render]\narithmetic = \"fast\"\n").unwrap();
    let (ok, _, err) = info(&[]);
    assert!(!ok && err.contains("[render] arithmetic 'fast' must be"), "{err}");
    let o = phitrace(&[
        "render",
        "builtin:cornell",
        "--arithmetic",
        "fast",
        "-o",
        dir.path().join("x.exr").to_str().unwrap(),
    ]);
    assert!(!o.status.success() && stderr(&o).contains("invalid value 'fast' for '--arithmetic"), "{}", stderr(&o));
    assert!(!dir.path().join("x.exr").exists());
}

#[test]
fn info_lists_sections() {
    let o = phitrace(&["info", "builtin:cornell"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for s in [
        "triangles  32",
        "lights     2 (2 emissive triangles)",
        "traversal  every ray tests all 4 triangle blocks",
        if phitrace_shared::kernel::Isa::best().has_fma() {
            "arithmetic triangle tests with fused multiply-adds"
        } else {
            "arithmetic triangle tests with separate multiplications and additions"
        },
        "bvh_nodes",
        "sobol_directions",
        "materials",
    ] {
        assert!(out.contains(s), "'{s}' missing from:\n{out}");
    }
}

#[test]
fn bad_input_gives_a_clear_error_and_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.exr");
    let o = out.to_str().unwrap();
    let tiff = dir.path().join("x.tiff");
    // Inputs that are not files, or are too big, refused before they are read.
    let inputs = tempfile::tempdir().unwrap();
    let link = |name: &str| {
        let p = inputs.path().join(name);
        std::os::unix::fs::symlink("/dev/zero", &p).unwrap();
        p.to_string_lossy().into_owned()
    };
    let (zero_glb, zero_toml, zero_hdr) = (link("zero.glb"), link("zero.toml"), link("zero.hdr"));
    let fifo = inputs.path().join("pipe.glb");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let fifo = fifo.to_string_lossy().into_owned();
    let big = inputs.path().join("big.glb");
    std::fs::write(&big, vec![0u8; 4096]).unwrap();
    let big = big.to_string_lossy().into_owned();
    let cases: &[(&[&str], &str)] = &[
        (&["render", &zero_glb, "-o", o], "zero.glb: not a regular file (it is a character device)"),
        (&["render", &zero_toml, "-o", o], "zero.toml: not a regular file (it is a character device)"),
        (&["render", "builtin:cornell", "--env", &zero_hdr, "-o", o], "not a regular file (it is a character device)"),
        (&["render", &fifo, "-o", o], "pipe.glb: not a regular file (it is a pipe)"),
        (&["render", &big, "--max-file-size", "1K", "-o", o], "4096 bytes is more than the 1024 bytes a file may have"),
        (&["render", &big, "--max-file-size", "1X", "-o", o], "'1X' is not a size"),
        (
            &["render", "builtin:cornell", "--res", "16384x16384", "--device", "mic:64", "-o", o],
            "resolution 16384x16384 needs 526.0 GiB for its film and image",
        ),
        (&["render", "builtin:nope", "-o", o], "unknown built-in scene 'nope'"),
        (&["render", "scene.glb", "-o", o], "scene.glb: No such file"),
        (&["render", "builtin:cornell", "--look-at", "1,2", "-o", o], "is not three numbers"),
        (&["render", "builtin:cornell", "--env-strength", "-2", "-o", o], "--env-strength -2 must be >= 0"),
        (&["render", "builtin:cornell", "--fov", "NaN", "-o", o], "--fov NaN is not a finite number"),
        (&["render", "builtin:cornell", "--res", "0x10", "-o", o], "sizes must be at least 1"),
        (&["render", "builtin:cornell", "--res", "100000x100000", "-o", o], "resolution 100000x100000 is too large"),
        (&["render", "builtin:cornell", "--res", "axb", "-o", o], "is not a size"),
        (&["render", "builtin:cornell", "--samples", "0", "-o", o], "--samples must be at least 1"),
        (&["render", "builtin:cornell", "--bounces", "2650", "-o", o], "exceeds the Sobol table's limit of 2649"),
        (&["render", "builtin:cornell", "--device", "gpu:3", "-o", o], "device spec 'gpu:3' is not understood"),
        (&["render", "builtin:cornell", "--device", "omp:0", "-o", o], "must be at least 1"),
        (&["render", "builtin:cornell", "--detail=-1", "-o", o], "--detail -1 must be in (0, 4]"),
        (&["render", "builtin:cornell", "-o", "/nonexistent-dir/x.exr"], "cannot write '/nonexistent-dir/x.exr'"),
        (&["render", "builtin:cornell", "-o", tiff.to_str().unwrap()], "unknown image format"),
        (
            &["render", "builtin:cornell", "--passes", "0", "-o", o],
            "--passes 0 must be between 1 and the sample count (64)",
        ),
        (&["render", "builtin:cornell", "--passes", "1000000", "-o", o], "--passes 1000000 must be between 1"),
        (&["render", "builtin:cornell", "--watchdog", "-1", "-o", o], "--watchdog -1 must be 0 (off) or a number"),
        (
            &["render", "builtin:cornell", "--device", "mic", "--coprocessor-threads", "100000", "-o", o],
            "100000 threads asked for each coprocessor; it runs 1 to 1024",
        ),
        (
            &["render", "builtin:cornell", "--device", "mic", "--coprocessor-threads", "0", "-o", o],
            "0 threads asked for",
        ),
        (
            &["render", "builtin:cornell", "--device", "mic", "--coprocessor-cores", "999", "-o", o],
            "999 cores asked for each coprocessor; it takes 1 to the",
        ),
    ];
    for (args, message) in cases {
        let r = phitrace(args);
        assert!(!r.status.success(), "{args:?} succeeded");
        let err = stderr(&r);
        assert!(err.contains(message), "{args:?}: expected '{message}' in: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert!(entries(dir.path()).is_empty(), "{args:?} left {:?}", entries(dir.path()));
    }
}

#[test]
fn mic_device_from_the_command_line_matches_omp_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let (mic, omp) = (dir.path().join("mic.exr"), dir.path().join("omp.exr"));
    for (device, out) in [("mic:2", &mic), ("omp:2", &omp)] {
        let o = phitrace(&[
            "render",
            "builtin:cornell",
            "--res",
            "40x30",
            "--samples",
            "3",
            "--device",
            device,
            "--tile",
            "16",
            "--coprocessor-threads",
            "3",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{device}: {}", stderr(&o));
        if device.starts_with("mic") {
            assert!(stderr(&o).contains("tiles with no copy"), "{}", stderr(&o));
        }
    }
    assert_eq!(std::fs::read(&mic).unwrap(), std::fs::read(&omp).unwrap());
}

#[test]
fn scene_file_render_settings_apply_unless_given_on_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("scene.toml");
    std::fs::write(&toml, "model = \"builtin:cornell\"\n[render]\nresolution = [20, 10]\nsamples = 3\ntile = 8\n")
        .unwrap();
    let stats = dir.path().join("s.json");
    let out = dir.path().join("o.exr");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "render",
            toml.to_str().unwrap(),
            "-q",
            "-o",
            out.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = phitrace(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read_to_string(&stats).unwrap()
    };
    let parsed = |text: String| -> serde_json::Value { serde_json::from_str(&text).expect("the stats are JSON") };
    let json = parsed(run(&[]));
    assert!(
        json["samples_per_pixel"] == 3 && json["tile"] == serde_json::json!([8, 8]) && json["width"] == 20,
        "{json}"
    );
    let json = parsed(run(&["--samples", "5", "--tile", "4"]));
    assert!(json["samples_per_pixel"] == 5 && json["tile"] == serde_json::json!([4, 4]), "{json}");
}

/// A scene file's sampler and adaptive settings apply unless the command
/// line gives its own; a sampler the renderer lacks is named in the error.
#[test]
fn scene_files_pick_the_sampler_and_adaptive_sampling() {
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("scene.toml");
    let exr = dir.path().join("out.exr");
    let render = |extra: &[&str]| {
        let args = ["render", toml.to_str().unwrap(), "--res", "16x16", "--samples", "32", "--device", "omp:2"];
        let o = phitrace(&[&args[..], &["-o", exr.to_str().unwrap()], extra].concat());
        (o.status.success(), stderr(&o))
    };
    let body =
        "model = \"builtin:cornell\"\n[render]\nsampler = \"sobol-cp\"\nadaptive = 0.05\nadaptive_min_samples = 8\n";
    std::fs::write(&toml, body).unwrap();
    let (ok, err) = render(&[]);
    assert!(ok && err.contains("32 spp sobol-cp (adaptive 0.05:"), "{err}");
    let (ok, err) = render(&["--sampler", "sobol-owen", "--adaptive", "0"]);
    assert!(ok && err.contains("32 spp sobol-owen") && !err.contains("adaptive"), "{err}");
    std::fs::write(&toml, "model = \"builtin:cornell\"\n[render]\nsampler = \"halton\"\n").unwrap();
    let (ok, err) = render(&[]);
    assert!(!ok && err.contains("sampler 'halton' must be \"sobol-owen\" or \"sobol-cp\""), "{err}");
    std::fs::write(&toml, "model = \"builtin:cornell\"\n[render]\nadaptive = -1\n").unwrap();
    let (ok, err) = render(&[]);
    assert!(!ok && err.contains("--adaptive -1 must be a threshold of at least 0"), "{err}");
}

/// A model without a camera is framed with one warning saying what to set,
/// none where a scene file (or the command line) gives the camera.
#[test]
fn a_given_camera_silences_the_framing_warning() {
    let dir = tempfile::tempdir().unwrap();
    let positions: Vec<u8> =
        [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]].concat().iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(dir.path().join("tri.bin"), &positions).unwrap();
    let gltf = r#"{"asset":{"version":"2.0"},"buffers":[{"uri":"tri.bin","byteLength":36}],
        "bufferViews":[{"buffer":0,"byteLength":36}],
        "accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}],
        "meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}],"nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]}"#;
    std::fs::write(dir.path().join("tri.gltf"), gltf).unwrap();
    std::fs::write(
        dir.path().join("tri.toml"),
        "model = \"tri.gltf\"\n[camera]\nlook_from = [0.3, 0.3, 3.0]\nlook_at = [0.3, 0.3, 0.0]\n",
    )
    .unwrap();
    let out = dir.path().join("out.exr");
    let render = |scene: &str, extra: &[&str]| {
        let path = dir.path().join(scene);
        let args =
            ["render", path.to_str().unwrap(), "--res", "8x8", "--samples", "1", "-q", "-o", out.to_str().unwrap()];
        let o = phitrace(&[&args[..], extra].concat());
        assert!(o.status.success(), "{}", stderr(&o));
        stderr(&o)
    };
    let framed = render("tri.gltf", &[]);
    assert_eq!(framed.matches("no camera").count(), 1, "one warning: {framed}");
    assert!(framed.contains("tri.gltf has no camera: framing its bounding box"), "{framed}");
    assert!(!render("tri.toml", &[]).contains("no camera"));
    assert!(!render("tri.gltf", &["--look-from", "0,0,3", "--look-at", "0,0,0"]).contains("no camera"));
}
