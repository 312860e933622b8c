//! Every shipped primitive loads, still achieves the success its manifest
//! records in the physics it was measured in (`eval.physics`, the original
//! physics where the manifest names none), and does no worse in the default
//! physics.

use std::process::Command;

#[test]
fn shipped_primitives_reproduce_their_manifests() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("primitives");
    let mut checked = 0;
    for entry in std::fs::read_dir(&root).expect("primitives/ exists") {
        let dir = entry.unwrap().path();
        let manifest = dir.join("manifest.json");
        if !manifest.exists() {
            continue;
        }
        let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
        let expected = m["eval"]["success_rate"].as_f64().unwrap();
        let (episodes, first) = (
            m["eval"]["episodes"].as_u64().unwrap(),
            m["eval"]["first_seed"].as_u64().unwrap(),
        );
        assert_eq!(episodes, 100, "{}: manifests record 100 episodes", dir.display());
        let eval = |physics: Option<&str>| {
            let mut args = vec![
                "eval".to_string(),
                dir.display().to_string(),
                "--episodes".into(),
                "100".into(),
                "--seed".into(),
                first.to_string(),
            ];
            if let Some(p) = physics {
                args.extend(["--physics".to_string(), p.to_string()]);
            }
            let out = Command::new(env!("CARGO_BIN_EXE_qmp")).args(&args).output().unwrap();
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            let line = String::from_utf8_lossy(&out.stdout);
            let v: serde_json::Value = serde_json::from_str(line.lines().last().unwrap()).unwrap();
            v
        };
        // A preset's name, or every field (a custom physics `qmp eval` cannot name).
        let measured_in = match &m["eval"]["physics"] {
            serde_json::Value::Null => Some("original"),
            p => p.as_str(),
        };
        if let Some(physics) = measured_in {
            let got = eval(Some(physics))["success_rate"].as_f64().unwrap();
            assert!(
                (got - expected).abs() <= 0.05,
                "{}: manifest says {expected} in the {physics} physics, measured {got}",
                dir.display()
            );
        }
        let v = eval(None);
        let here = v["success_rate"].as_f64().unwrap();
        assert!(
            here >= expected - 0.05,
            "{}: manifest says {expected}, {here} in the default physics",
            dir.display()
        );
        assert_eq!(v["task"], m["task"]);
        checked += 1;
    }
    assert!(checked >= 1, "no shipped primitive found under {}", root.display());
}
