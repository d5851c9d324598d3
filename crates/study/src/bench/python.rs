//! The Python baselines (PyTorch, MuJoCo) a benchmark compares against.

use crate::error::{bail, Context};

/// Runs `python benches/SCRIPT ARGS` (a PyTorch or MuJoCo baseline, asked for by the option
/// `flag`) and parses the JSON object it prints last; any failure is one error naming the
/// option, the script and its last line of stderr.
pub fn python_bench(
    flag: &str,
    python: &std::path::Path,
    script: &str,
    args: &[&str],
) -> crate::Result<serde_json::Value> {
    let path = format!("{}/../../benches/{script}", env!("CARGO_MANIFEST_DIR"));
    let output = std::process::Command::new(python)
        .arg(&path)
        .args(args)
        .output()
        .with_context(|| format!("{flag} {}: cannot run", python.display()))?;
    if !output.status.success() {
        let err = String::from_utf8_lossy(&output.stderr);
        let last = err.lines().last().unwrap_or("no output");
        let hint = missing_module(last)
            .map(|m| format!(" (install it: {} -m pip install {m})", python.display()))
            .unwrap_or_default();
        bail!("{flag}: {path} failed: {last}{hint}");
    }
    let text = String::from_utf8_lossy(&output.stdout);
    let line = text.lines().last().unwrap_or("");
    serde_json::from_str(line).with_context(|| format!("{flag}: not JSON: {line}"))
}

/// The module a Python error line says is missing (`No module named 'torch'`), its top-level
/// package: what to `pip install` (the baselines' modules are named as their packages).
fn missing_module(line: &str) -> Option<&str> {
    let name = line.split("No module named '").nth(1)?.split('\'').next()?;
    name.split('.').next().filter(|n| !n.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_python_module_is_named_for_pip() {
        let line = "ModuleNotFoundError: No module named 'torch'";
        assert_eq!(missing_module(line), Some("torch"));
        let line = "ModuleNotFoundError: No module named 'transformers.models'";
        assert_eq!(missing_module(line), Some("transformers"));
        assert_eq!(missing_module("ValueError: bad shape"), None);
        assert_eq!(missing_module("No module named ''"), None);
    }
}
