//! `docs/cli.md`: every command's `--help`, generated from the commands themselves
//! (`tinydt cli-reference > docs/cli.md`; a test fails when the file and the help differ).

/// Width the reference's help is wrapped to.
const WIDTH: usize = 100;

/// The reference of `root` (the `tinydt` command) as Markdown.
pub fn markdown(mut root: clap::Command) -> String {
    root.build();
    let mut out = String::from(
        "# The `tinydt` command-line reference\n\n\
         Every command's `--help`, generated from the commands themselves by `tinydt \
         cli-reference > docs/cli.md` (a test fails when this file and the help differ). \
         What each command is for: [commands.md](commands.md).\n",
    );
    section(&mut out, &mut root, "tinydt");
    out
}

fn section(out: &mut String, cmd: &mut clap::Command, path: &str) {
    let mut c = cmd.clone().term_width(WIDTH).max_term_width(WIDTH);
    let help = c.render_long_help().to_string();
    out.push_str(&format!(
        "\n## `{path}`\n\n```text\n{}\n```\n",
        help.trim_end()
    ));
    for sub in cmd.get_subcommands_mut() {
        if sub.is_hide_set() || sub.get_name() == "help" {
            continue;
        }
        let name = format!("{path} {}", sub.get_name());
        section(out, sub, &name);
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    #[test]
    fn docs_cli_md_is_the_commands_help() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/cli.md");
        let file = std::fs::read_to_string(path).unwrap_or_default();
        let now = super::markdown(crate::Cli::command());
        assert!(
            file == now,
            "docs/cli.md differs from the commands' help: run \
             `cargo run -p dt-cli -- cli-reference > docs/cli.md`"
        );
        assert!(now.contains("## `tinydt bench runtime`") && now.contains("--target-sweep"));
    }
}
