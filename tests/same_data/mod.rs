//! What two run folders of the same points must share: every table and array, wall-clock
//! measurements aside (used by `tests/shards.rs` and `tests/kill_resume.rs`).

use std::path::Path;

/// Wall-clock measurements are the only fields two runs of the same points may not share.
pub fn is_wall(key: &str) -> bool {
    key.starts_with("wall")
        || key.starts_with("heap")
        || key == "started_utc"
        || key == "points_computed"
}

fn strip(v: serde_json::Value) -> serde_json::Value {
    match v {
        // A fit of a wall-clock quantity is a measurement too.
        serde_json::Value::Object(m)
            if m.get("quantity")
                .and_then(|q| q.as_str())
                .is_some_and(is_wall) =>
        {
            serde_json::Value::Null
        }
        serde_json::Value::Object(m) => m
            .into_iter()
            .filter(|(k, _)| !is_wall(k))
            .map(|(k, v)| (k, strip(v)))
            .collect(),
        serde_json::Value::Array(a) => a.into_iter().map(strip).collect(),
        other => other,
    }
}

fn csv_rows(text: &str) -> Vec<Vec<String>> {
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !is_wall(&header[i]))
        .collect();
    std::iter::once(header)
        .chain(lines.map(|l| l.split(',').map(str::to_string).collect()))
        .map(|r| keep.iter().filter_map(|&i| r.get(i).cloned()).collect())
        .collect()
}

/// Asserts that every table and array of `a` equals `b`'s; returns how many were compared.
pub fn same_data(a: &Path, b: &Path) -> usize {
    let mut n = 0;
    for e in std::fs::read_dir(a).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let (pa, pb) = (a.join(&name), b.join(&name));
        if !pa.is_file()
            || name == "manifest.json"
            || is_wall(&name)
            || name.ends_with(".png")
            || name.ends_with(".svg")
        {
            continue;
        }
        let (x, y) = (
            std::fs::read(&pa).unwrap(),
            std::fs::read(&pb).expect(&name),
        );
        if name.ends_with(".json") {
            let (jx, jy): (serde_json::Value, serde_json::Value) = (
                serde_json::from_slice(&x).unwrap(),
                serde_json::from_slice(&y).unwrap(),
            );
            assert_eq!(strip(jx), strip(jy), "{name}");
        } else if name.ends_with(".csv") {
            let (sx, sy) = (String::from_utf8(x).unwrap(), String::from_utf8(y).unwrap());
            assert_eq!(csv_rows(&sx), csv_rows(&sy), "{name}");
        } else {
            assert_eq!(x, y, "{name}");
        }
        n += 1;
    }
    n
}
