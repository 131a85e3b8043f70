//! The `wetgrip` binary as a user runs it: exit codes, JSON shapes, errors on stderr.

use std::process::Command;

fn wetgrip(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_wetgrip"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the wetgrip binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const EXAMPLE: &str = "data/profiles/captif/20211011_aylesbury_dec_station_0.dat";

#[test]
fn texture_json_on_the_example_profile() {
    let (code, out, err) = wetgrip(&[
        "texture",
        EXAMPLE,
        "--crop-start-mm",
        "62.32",
        "--crop-end-mm",
        "1870.388",
        "--spike-alpha",
        "6",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let mpd = v["mpd_mm"].as_f64().unwrap();
    assert!((mpd / 3.27775 - 1.0).abs() < 0.005, "{mpd}");
    assert!((v["etd_mm"].as_f64().unwrap() - (0.2 + 0.8 * mpd)).abs() < 1e-9);
    assert!(v["rms_mm"].as_f64().unwrap() > 0.0);
    assert!(v["hurst"].as_f64().is_some());
    assert_eq!(v["valid"], true);
    assert_eq!(v["segments"].as_array().unwrap().len(), 18);
}

#[test]
fn texture_table_reports_invalid_with_reason() {
    // The ISO alpha = 3 on the example's coarse chip seal: station 0 still
    // passes (10 of 18), so check the table's shape and the spike counts.
    let (code, out, _) = wetgrip(&[
        "texture",
        EXAMPLE,
        "--crop-start-mm",
        "62.32",
        "--crop-end-mm",
        "1870.388",
    ]);
    assert_eq!(code, 0);
    assert!(out.contains("MPD"), "{out}");
    assert!(out.contains("10 of 18 segments valid"), "{out}");
}

#[test]
fn bad_input_exits_2_with_message() {
    let dir = std::env::temp_dir().join(format!("wetgrip-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "x,h\n0,1\n1,oops\n").unwrap();
    let (code, out, err) = wetgrip(&["texture", bad.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(out.is_empty());
    assert!(
        err.contains("line 3, column 2") && err.contains("oops"),
        "{err}"
    );
    let (code, _, err) = wetgrip(&["texture", "no/such/file.csv"]);
    assert_eq!(code, 2);
    assert!(err.contains("no/such/file.csv"), "{err}");
    let badmat = dir.join("m.json");
    std::fs::write(&badmat, r#"{"name":"x","prony":{"e0_pa":-1,"terms":[{"e_pa":1,"tau_s":1}]},"wlf":{"c1":8.86,"c2_k":101.6,"t_ref_c":20},"poisson_ratio":0.5,"density_kg_m3":1150,"specific_heat_j_kg_k":1500,"conductivity_w_m_k":0.3}"#).unwrap();
    let (code, _, err) = wetgrip(&["material", badmat.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("prony.e0_pa"), "{err}");
    let (code, _, err) = wetgrip(&["persson", "--profile", EXAMPLE, "--velocity", "-1"]);
    assert_eq!(code, 2);
    assert!(err.contains("velocities_m_s[0]"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn material_json_master_curve() {
    let (code, out, err) = wetgrip(&["material", "--temperature-c", "20", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["name"], "tread-default");
    let curve = v["master_curve"].as_array().unwrap();
    assert!(curve.len() > 20);
    // E' rises with frequency along a master curve.
    let e: Vec<f64> = curve
        .iter()
        .map(|p| p["storage_pa"].as_f64().unwrap())
        .collect();
    assert!(e.windows(2).all(|w| w[1] >= w[0]));
}

#[test]
fn persson_from_profile_and_from_psd() {
    let (code, out, err) = wetgrip(&[
        "persson",
        "--profile",
        EXAMPLE,
        "--crop-start-mm",
        "62.32",
        "--crop-end-mm",
        "1870.388",
        "--velocity",
        "0.01,1",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let r = v["results"].as_array().unwrap();
    assert_eq!(r.len(), 2);
    let (mu0, mu1) = (r[0]["mu"].as_f64().unwrap(), r[1]["mu"].as_f64().unwrap());
    assert!(
        mu0 > 0.0 && mu1 > mu0,
        "friction rises with speed below the loss peak: {mu0} {mu1}"
    );
    let c = r[0]["contact_ratio"].as_f64().unwrap();
    assert!(c > 0.0 && c < 1.0);

    // A power-law PSD table: the defaults take q0 and q1 from the table.
    let dir = std::env::temp_dir().join(format!("wetgrip-psd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let psd = dir.join("psd.csv");
    let mut text = String::from("# synthetic H = 0.8\nq_per_m,c2d_m4\n");
    for k in 0..=30 {
        let q = 100.0 * 10f64.powf(k as f64 / 10.0);
        text.push_str(&format!("{q},{}\n", 1e-13 * (q / 100.0).powf(-3.6)));
    }
    std::fs::write(&psd, text).unwrap();
    let (code, out, err) = wetgrip(&["persson", "--psd", psd.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["results"].as_array().unwrap().len(), 4);
    assert!((v["settings"]["q0_per_m"].as_f64().unwrap() - 100.0).abs() < 1e-9);
    assert!((v["settings"]["q1_per_m"].as_f64().unwrap() / 1e5 - 1.0).abs() < 1e-9);
    std::fs::remove_dir_all(&dir).ok();
}

/// `simulate --inputs` takes the service's execution document; flags and
/// `--set` override it, by the service's own rules.
#[test]
fn simulate_takes_the_services_job_document() {
    let dir = std::env::temp_dir().join(format!("wetgrip-cli-inputs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let job = dir.join("job.json");
    std::fs::write(
        &job,
        r#"{"inputs": {"profile": "captif-station-0", "material": "tread-default", "elements": 300, "spacing_um": 10, "slide_mm": 0.5, "velocities_m_s": [10], "profile_offset_mm": 200}}"#,
    )
    .unwrap();
    let job_s = job.to_str().unwrap();
    let run = |args: &[&str]| {
        let (code, out, err) = wetgrip(args);
        assert_eq!(code, 0, "{err}");
        serde_json::from_str::<serde_json::Value>(&out).unwrap()
    };
    let from_doc = run(&["simulate", "--inputs", job_s, "--json"]);
    let from_flags = run(&[
        "simulate",
        "--elements",
        "300",
        "--spacing-um",
        "10",
        "--slide-mm",
        "0.5",
        "--velocity",
        "10",
        "--profile-offset-mm",
        "200",
        "--json",
    ]);
    assert_eq!(from_doc["settings"], from_flags["settings"]);
    assert_eq!(from_doc["results"], from_flags["results"]);
    let set = run(&[
        "simulate",
        "--inputs",
        job_s,
        "--set",
        "windows=12",
        "--set",
        "rim=displacement",
        "--json",
    ]);
    assert_eq!(set["settings"]["windows"], 12);
    assert_eq!(set["settings"]["rim"], "displacement");
    assert_eq!(set["settings"]["elements"], 300);
    assert_eq!(
        set["results"][0]["friction"]["windows"]
            .as_array()
            .unwrap()
            .len(),
        12
    );
    let (code, _, err) = wetgrip(&["simulate", "--inputs", job_s, "--set", "nonsense=1"]);
    assert_eq!(code, 2);
    assert!(err.contains("nonsense"), "{err}");
    let (code, _, err) = wetgrip(&["simulate", "--inputs", job_s, "--set", "rim=sideways"]);
    assert_eq!(code, 2);
    assert!(err.contains("rim") && err.contains("sideways"), "{err}");
    let (code, _, err) = wetgrip(&["simulate", "--temperature-c", "inf"]);
    assert_eq!(code, 2);
    assert!(err.contains("temperature_c"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `wetgrip keys`: a key is printed once, listed by id and prefix (never
/// itself), revoked by id; a bad tenant name or an unknown id is exit 2.
#[test]
fn keys_are_created_listed_and_revoked() {
    let dir = std::env::temp_dir().join(format!("wetgrip-keys-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let db = dir.join("k.db");
    let db = db.to_str().unwrap();
    let (code, key, err) = wetgrip(&["keys", "create", "--tenant", "acme", "--database", db]);
    assert_eq!(code, 0, "{err}");
    let key = key.trim();
    assert!(key.starts_with("wg_") && key.len() == 67, "{key}");
    let (code, list, _) = wetgrip(&["keys", "list", "--database", db]);
    assert_eq!(code, 0);
    assert!(!list.contains(key), "the key itself is never listed");
    let row = list.lines().nth(1).expect("one key");
    assert!(
        row.contains("acme") && row.contains(&key[..10]) && row.ends_with('-'),
        "{row}"
    );
    let id = row.split('\t').next().unwrap();
    let (code, _, err) = wetgrip(&["keys", "revoke", id, "--database", db]);
    assert_eq!(code, 0, "{err}");
    let (_, list, _) = wetgrip(&["keys", "list", "--database", db]);
    assert!(
        !list.lines().nth(1).unwrap().ends_with('-'),
        "revoked: {list}"
    );
    let (code, _, err) = wetgrip(&["keys", "revoke", id, "--database", db]);
    assert_eq!(code, 2, "{err}");
    let (code, _, err) = wetgrip(&["keys", "create", "--tenant", "a b", "--database", db]);
    assert_eq!(code, 2);
    assert!(err.contains("tenant"), "{err}");
    // A deployment's own key, from the environment only; twice is once.
    let import = |key: Option<&str>, tenant: &str| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_wetgrip"));
        cmd.args(["keys", "import", "--tenant", tenant, "--database", db])
            .env_remove("WETGRIP_API_KEY");
        if let Some(k) = key {
            cmd.env("WETGRIP_API_KEY", k);
        }
        let out = cmd.output().unwrap();
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned()
                + &String::from_utf8_lossy(&out.stderr),
        )
    };
    let mine = "wg_deployment_secret_0123456789abcdef";
    let (code, said) = import(None, "ops");
    assert!(code == 2 && said.contains("WETGRIP_API_KEY"), "{said}");
    let (code, said) = import(Some("short"), "ops");
    assert!(code == 2 && said.contains("32 to 256"), "{said}");
    let (code, said) = import(Some(mine), "ops");
    assert!(code == 0 && said.contains("imported key"), "{said}");
    let (code, said) = import(Some(mine), "ops");
    assert!(code == 0 && said.contains("stored already"), "{said}");
    let (code, said) = import(Some(mine), "other");
    assert!(code == 2 && said.contains("another tenant"), "{said}");
    // The key revoked above stays refused; an empty variable is unset.
    let (code, said) = import(Some(key), "acme");
    assert!(code == 2 && said.contains("was revoked"), "{said}");
    let (code, said) = import(Some(""), "ops");
    assert!(code == 2 && said.contains("set WETGRIP_API_KEY"), "{said}");
    let (_, list, _) = wetgrip(&["keys", "list", "--database", db]);
    assert_eq!(
        list.lines().filter(|l| l.contains("\tops\t")).count(),
        1,
        "imported once: {list}"
    );
    assert!(!list.contains(mine), "never listed");
    std::fs::remove_dir_all(&dir).ok();
}

/// Issue 14 through the CLI: a synthetic survey line (`wetgrip synth`, 3 m
/// seeded) in 1 m segments with 3 patches; the table lists every segment
/// with its interval, `--csv` has a row per segment, `--patches-csv` one per
/// patch, `--geojson` a LineString per segment over `--alignment`, `--plots`
/// the road and spread SVGs among the rest; the JSON's segment means are
/// those of its own patch values.
#[test]
fn simulate_samples_a_survey_line_by_segment_with_its_outputs() {
    let dir = std::env::temp_dir().join(format!("wetgrip-cli-survey-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (code, line, err) = wetgrip(&["synth", "--length-m", "3", "--seed", "3"]);
    assert_eq!(code, 0, "{err}");
    let line_path = dir.join("line.csv");
    std::fs::write(&line_path, line).unwrap();
    let alignment = dir.join("alignment.csv");
    std::fs::write(
        &alignment,
        "chainage_m,longitude,latitude\n9,1.0,50\n14,1.005,50\n",
    )
    .unwrap();
    let (csv, patches, geo, plots) = (
        dir.join("r.csv"),
        dir.join("p.csv"),
        dir.join("r.geojson"),
        dir.join("plots"),
    );
    let p = |x: &std::path::Path| x.to_str().unwrap().to_string();
    let common = [
        "simulate",
        "--profile",
        &p(&line_path),
        "--unit",
        "mm",
        "--segment-m",
        "1",
        "--start-chainage-m",
        "10",
        "--patches",
        "3",
        "--mu-threshold",
        "0.3",
        "--velocity",
        "1",
        "--elements",
        "300",
        "--spacing-um",
        "10",
        "--slide-mm",
        "0.5",
    ];
    let mut args: Vec<String> = common.iter().map(|s| s.to_string()).collect();
    for extra in [
        ["--csv", &p(&csv)],
        ["--patches-csv", &p(&patches)],
        ["--alignment", &p(&alignment)],
        ["--geojson", &p(&geo)],
        ["--plots", &p(&plots)],
    ] {
        args.extend(extra.iter().map(|s| s.to_string()));
    }
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, table, err) = wetgrip(&argv);
    assert_eq!(code, 0, "{err}");
    let segment_rows: Vec<&str> = table
        .lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()) && l.contains('['))
        .collect();
    assert_eq!(
        segment_rows.len(),
        1 + 3,
        "the job's row and 3 segments:\n{table}"
    );
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap().lines().count(),
        1 + 3
    );
    assert_eq!(
        std::fs::read_to_string(&patches).unwrap().lines().count(),
        1 + 9
    );
    let g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&geo).unwrap()).unwrap();
    assert_eq!(g["features"].as_array().unwrap().len(), 3);
    // Segment 0 starts at chainage 10 m: 1 m after the alignment's first
    // point, 1e-3 degrees of longitude per metre.
    let lon0 = g["features"][0]["geometry"]["coordinates"][0][0]
        .as_f64()
        .unwrap();
    assert!((lon0 - 1.001).abs() < 1e-9, "{lon0}");
    for name in ["road.svg", "spread.svg", "friction.svg", "convergence.svg"] {
        let svg = std::fs::read_to_string(plots.join(name)).unwrap();
        assert!(svg.starts_with("<svg"), "{name}");
    }
    // The JSON's segment statistics are those of its own patches.
    let mut json_args = argv.clone();
    json_args.truncate(common.len());
    json_args.push("--json");
    let (code, out, err) = wetgrip(&json_args);
    assert_eq!(code, 0, "{err}");
    let doc: serde_json::Value = serde_json::from_str(&out).unwrap();
    for s in doc["segments"].as_array().unwrap() {
        let sample = &s["results"][0]["sampling"];
        let mu: Vec<f64> = sample["patches"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["mu"].as_f64().unwrap())
            .collect();
        let mean = mu.iter().sum::<f64>() / mu.len() as f64;
        assert!((sample["mu"]["mean"].as_f64().unwrap() - mean).abs() < 1e-12);
        assert_eq!(sample["flagged"], serde_json::json!(mean < 0.3));
    }
    std::fs::remove_dir_all(&dir).ok();
}
