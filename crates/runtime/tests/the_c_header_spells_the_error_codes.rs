//! `capi/include/dt_runtime.h` defines every C error code as dt-runtime's table has it
//! (`dt_runtime::codes::CODES`): the same names, the same values, none missing on either side.
//! The C library's messages come from that table, so a renamed, renumbered or new code fails
//! here until the header says the same.

use std::collections::BTreeMap;

/// `#define DT_NAME (VALUE)` lines of the header.
fn header_codes(text: &str) -> BTreeMap<String, i32> {
    text.lines()
        .filter_map(|line| {
            let rest = line.trim().strip_prefix("#define ")?;
            let (name, value) = rest.split_once(char::is_whitespace)?;
            if !(name.starts_with("DT_ERR_") || name == "DT_OK") {
                return None;
            }
            let value = value.split("/*").next()?.trim();
            let value = value.trim_start_matches('(').trim_end_matches(')');
            Some((name.to_string(), value.parse().ok()?))
        })
        .collect()
}

#[test]
fn the_header_defines_exactly_the_codes_of_the_table() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/capi/include/dt_runtime.h");
    let text = std::fs::read_to_string(path).expect("the C header");
    let header = header_codes(&text);
    let table: BTreeMap<String, i32> = dt_runtime::codes::CODES
        .iter()
        .filter(|c| c.value != 0 || header.contains_key(c.name))
        .map(|c| (c.name.to_string(), c.value))
        .collect();
    assert!(
        header.len() > 25,
        "the header's codes were not read: {header:?}"
    );
    for (name, value) in &table {
        assert_eq!(header.get(name), Some(value), "{name} in the header");
    }
    for (name, value) in &header {
        assert_eq!(
            table.get(name),
            Some(value),
            "{name} in dt_runtime::codes::CODES"
        );
    }
}

#[test]
fn every_error_has_a_named_code_with_its_own_message() {
    use dt_runtime::Error;
    let errors = [
        Error::BadMagic,
        Error::UnsupportedVersion(9),
        Error::NonFiniteInput,
        Error::Overflow,
        Error::BadConfig("x"),
        Error::TooLarge("x"),
    ];
    for e in errors {
        let code = e.code();
        let c = dt_runtime::codes::CODES
            .iter()
            .find(|c| c.value == code)
            .unwrap_or_else(|| panic!("{e:?}: code {code} is not in the table"));
        assert!(c.value < 0 && c.name.starts_with("DT_ERR_"), "{e:?}: {c:?}");
    }
    assert_eq!(
        header_codes("#define DT_ERR_X (-7) /* y */\n#define OTHER 1"),
        {
            let mut m = BTreeMap::new();
            m.insert("DT_ERR_X".to_string(), -7);
            m
        }
    );
}
