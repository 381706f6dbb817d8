//! The channel table of docs/channels.md lists exactly the file stems the loader accepts.

use epbr_core::io::CHANNEL_ALIASES;

#[test]
fn readme_channel_aliases_match_the_loader() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/channels.md"))
        .expect("docs/channels.md");
    let table: Vec<&str> = readme
        .lines()
        .skip_while(|l| !l.starts_with("| channel | file (aliases)"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .collect();
    assert!(!table.is_empty(), "no channel table in docs/channels.md");
    for (canonical, aliases) in CHANNEL_ALIASES {
        let row = table
            .iter()
            .find(|r| r.split('|').nth(2).is_some_and(|c| c.trim().starts_with(&format!("`{canonical}`"))))
            .unwrap_or_else(|| panic!("docs/channels.md has no row for {canonical}"));
        let column = row.split('|').nth(2).unwrap_or("");
        let listed: Vec<&str> = column.split('`').skip(1).step_by(2).collect();
        assert_eq!(listed, aliases.to_vec(), "docs/channels.md row for {canonical}: {column}");
    }
    assert_eq!(table.len(), CHANNEL_ALIASES.len(), "docs/channels.md lists channels the loader does not read");
}
