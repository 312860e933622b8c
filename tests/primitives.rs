//! Every shipped primitive loads and still achieves the success its manifest records.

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
        let out = Command::new(env!("CARGO_BIN_EXE_qmp"))
            .args([
                "eval",
                dir.to_str().unwrap(),
                "--episodes",
                "100",
                "--seed",
                &first.to_string(),
            ])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let line = String::from_utf8_lossy(&out.stdout);
        let v: serde_json::Value = serde_json::from_str(line.lines().last().unwrap()).unwrap();
        let got = v["success_rate"].as_f64().unwrap();
        assert!(
            (got - expected).abs() <= 0.05,
            "{}: manifest says {expected}, measured {got}",
            dir.display()
        );
        assert_eq!(v["task"], m["task"]);
        checked += 1;
    }
    assert!(checked >= 1, "no shipped primitive found under {}", root.display());
}
