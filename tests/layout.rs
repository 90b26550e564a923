//! The layout rules of docs/architecture.md (issue 16), checked on the tree:
//! no Rust source file over 800 lines outside its tests, no page script over
//! 600 lines, a module doc at the head of every folder's module, and no
//! import cycle between the core's top-level modules
//! (scripts/check-imports.sh).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const MAX_RUST_LINES: usize = 800;
const MAX_JS_LINES: usize = 600;

fn files(dir: &Path, ext: &str, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("directory entry").path();
        if path.is_dir() {
            files(&path, ext, out);
        } else if path.extension().is_some_and(|x| x == ext) {
            out.push(path);
        }
    }
}

fn rel(p: &Path) -> String {
    p.strip_prefix(ROOT).unwrap_or(p).display().to_string()
}

/// Lines of a Rust file before its test module (`#[cfg(test)]` then `mod tests`
/// at the start of a line), all of them when it has none.
fn lines_outside_tests(text: &str) -> usize {
    let lines: Vec<&str> = text.lines().collect();
    lines.windows(2).position(|w| w[0].trim() == "#[cfg(test)]" && w[1].starts_with("mod tests")).unwrap_or(lines.len())
}

/// "path: n lines" for each file whose `count` of lines is over `max`.
fn longer_than(paths: &[PathBuf], max: usize, count: impl Fn(&str) -> usize) -> Vec<String> {
    paths
        .iter()
        .filter_map(|p| {
            let n = count(&fs::read_to_string(p).expect("read"));
            (n > max).then(|| format!("{}: {n} lines", rel(p)))
        })
        .collect()
}

#[test]
fn no_rust_source_is_over_800_lines_outside_its_tests() {
    let mut rs = Vec::new();
    files(&Path::new(ROOT).join("src"), "rs", &mut rs);
    files(&Path::new(ROOT).join("wasm").join("src"), "rs", &mut rs);
    assert!(rs.len() > 40, "found only {} Rust files", rs.len());
    rs.retain(|p| !matches!(p.file_name().and_then(|n| n.to_str()), Some("tests.rs" | "proptests.rs")));
    let too_long = longer_than(&rs, MAX_RUST_LINES, lines_outside_tests);
    assert!(too_long.is_empty(), "over {MAX_RUST_LINES} lines: {too_long:?}");
}

#[test]
fn no_page_script_is_over_600_lines() {
    let mut js = Vec::new();
    files(&Path::new(ROOT).join("www"), "js", &mut js);
    js.retain(|p| !p.starts_with(Path::new(ROOT).join("www").join("pkg")));
    assert!(js.len() > 20, "found only {} page scripts", js.len());
    let too_long = longer_than(&js, MAX_JS_LINES, |text| text.lines().count());
    assert!(too_long.is_empty(), "over {MAX_JS_LINES} lines: {too_long:?}");
}

#[test]
fn every_folder_of_the_core_opens_with_a_module_doc() {
    let mut missing = Vec::new();
    let mut seen = 0;
    let mut stack = vec![Path::new(ROOT).join("src"), Path::new(ROOT).join("wasm").join("src")];
    while let Some(dir) = stack.pop() {
        for entry in fs::read_dir(&dir).expect("read dir") {
            let path = entry.expect("entry").path();
            if !path.is_dir() {
                continue;
            }
            stack.push(path.clone());
            // src/bin holds one folder per binary and no code of its own.
            if path.file_name().is_some_and(|n| n == "bin") {
                continue;
            }
            seen += 1;
            // The folder's module: its mod.rs, the file of its name beside
            // it, or a binary's main.rs.
            let module = [path.join("mod.rs"), path.with_extension("rs"), path.join("main.rs")].into_iter().find(|p| p.is_file());
            match module {
                Some(m) if fs::read_to_string(&m).expect("read").starts_with("//!") => {}
                Some(m) => missing.push(format!("{} (its module {} has no //! doc at its top)", rel(&path), rel(&m))),
                None => missing.push(format!("{} (no mod.rs, {}.rs or main.rs)", rel(&path), rel(&path))),
            }
        }
    }
    assert!(seen >= 8, "found only {seen} folders");
    assert!(missing.is_empty(), "folders without a module doc: {missing:?}");
}

#[test]
fn the_core_modules_import_one_another_without_a_cycle() {
    let out = Command::new("bash").arg(Path::new(ROOT).join("scripts").join("check-imports.sh")).output().expect("run scripts/check-imports.sh");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "scripts/check-imports.sh failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    // It found the edges it judges (the analysis imports the solvers).
    assert!(stdout.lines().any(|l| l == "analysis solve"), "no 'analysis solve' edge in:\n{stdout}");
    assert!(stdout.contains("no import cycle"));
}

#[test]
fn the_test_module_is_found_where_it_starts() {
    let text = "//! doc\nfn a() {}\n\n#[cfg(test)]\nmod tests {\n    #[test]\n    fn t() {}\n}\n";
    assert_eq!(lines_outside_tests(text), 3);
    assert_eq!(lines_outside_tests("fn a() {}\n#[cfg(test)]\nmod tests;\n"), 1);
    assert_eq!(lines_outside_tests("fn a() {}\nfn b() {}\n"), 2);
}
