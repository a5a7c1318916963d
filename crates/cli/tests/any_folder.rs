//! Issue 17, item 0: an installed `planguard` works from any folder. The default robot,
//! scenarios and tasks are built in; a file that exists where the command runs still wins.

use std::path::PathBuf;
use std::process::Command;

fn elsewhere(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-anywhere-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn planguard(dir: &PathBuf, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_planguard"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn the_default_assets_are_read_from_the_binary_outside_the_repository() {
    let dir = elsewhere("defaults");
    // It used to stop on "cannot read assets/scenarios/ser.toml".
    let r = planguard(&dir, &["sim", "run", "--episodes", "1", "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = planguard(&dir, &["robot", "check", "assets/robots/fetch.urdf"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // A missing file that is not a shipped asset is still an error naming it.
    let r = planguard(
        &dir,
        &["sim", "run", "--scenario", "assets/scenarios/mine.toml"],
    );
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("assets/scenarios/mine.toml"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn exported_assets_can_be_edited_and_a_file_that_exists_wins() {
    let dir = elsewhere("export");
    let r = planguard(&dir, &["assets", "export", "assets"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let ser = dir.join("assets/scenarios/ser.toml");
    let text = std::fs::read_to_string(&ser).unwrap();
    // An edited copy is read, not the built-in one: a misspelt key in it is refused.
    std::fs::write(&ser, text.replacen("height = 0.72", "heigth = 0.72", 1)).unwrap();
    let r = planguard(&dir, &["sim", "run", "--episodes", "1"]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("heigth"));
    // Exporting again does not overwrite the edit.
    let r = planguard(&dir, &["assets", "export", "assets"]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("ser.toml"));
    let _ = std::fs::remove_dir_all(&dir);
}
