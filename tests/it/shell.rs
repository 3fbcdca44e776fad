//! `swarmrig completions` and `swarmrig man`: generated from the command
//! line itself, checked by the shell that reads them (`bash -n`) and for
//! every subcommand.

use std::process::Command;

use crate::common::{stderr, stdout, swarmrig};

/// Every subcommand `swarmrig --help` lists.
fn subcommands() -> Vec<String> {
    let help = stdout(&swarmrig(&["--help"]));
    let listed = help.split("Commands:").nth(1).expect("a command list");
    let listed = listed.split("Options:").next().unwrap();
    listed
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|w| *w != "help")
        .map(str::to_string)
        .collect()
}

#[test]
fn completion_scripts_cover_every_subcommand_and_bash_reads_its_own() {
    let commands = subcommands();
    assert!(
        commands.iter().any(|c| c == "capture") && commands.len() > 15,
        "{commands:?}"
    );
    for shell in ["bash", "zsh", "fish"] {
        let o = swarmrig(&["completions", shell]);
        assert!(o.status.success(), "{shell}: {}", stderr(&o));
        let script = stdout(&o);
        for c in &commands {
            assert!(script.contains(c.as_str()), "{shell} completion lacks `{c}`");
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let bash = dir.path().join("swarmrig.bash");
    std::fs::write(&bash, stdout(&swarmrig(&["completions", "bash"]))).unwrap();
    let check = Command::new("bash").arg("-n").arg(&bash).output().unwrap();
    assert!(
        check.status.success(),
        "bash -n: {}",
        String::from_utf8_lossy(&check.stderr)
    );
    assert_eq!(
        swarmrig(&["completions", "tcsh"]).status.code(),
        Some(2),
        "an unknown shell is a usage error"
    );
}

#[test]
fn manual_pages_are_written_for_every_command() {
    let o = swarmrig(&["man"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).starts_with(".ie") || stdout(&o).contains(".TH swarmrig"),
        "roff: {}",
        &stdout(&o)[..200.min(stdout(&o).len())]
    );
    let dir = tempfile::tempdir().unwrap();
    let o = swarmrig(&["man", "--out", dir.path().to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    for c in subcommands() {
        let page = dir.path().join(format!("swarmrig-{c}.1"));
        let text = std::fs::read_to_string(&page).unwrap_or_else(|e| panic!("{}: {e}", page.display()));
        assert!(text.contains(".TH"), "{}", page.display());
    }
    assert!(
        dir.path().join("swarmrig-capture-chessboard.1").is_file(),
        "nested commands have pages too"
    );
}
