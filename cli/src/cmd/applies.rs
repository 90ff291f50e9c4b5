//! Which flags apply where. A command whose flags depend on its input (a
//! volume or a cloud) or on a mode (`--marching-cubes`, `--stage`) keeps one
//! table of [`Rule`]s beside its arguments; a flag given on the command line
//! where its rule does not hold is refused (exit 2) with one line naming the
//! flag and why, never ignored. Every flag of such a command is in its table
//! (the test below walks clap's tree), so a new flag must say where it
//! applies.

use super::user;
use anyhow::Result;
use clap::parser::ValueSource;

/// The flags given on the command line (`--iso`), not those at their
/// defaults: what [`Table::check`] looks at.
#[derive(Clone, Debug, Default)]
pub struct Given(Vec<String>);

impl Given {
    /// The flags of `cmd` (a command, its arguments defined) that `m` (its
    /// matches) took from the command line.
    pub fn of(cmd: &clap::Command, m: &clap::ArgMatches) -> Given {
        Given(
            cmd.get_arguments()
                .filter(|a| m.value_source(a.get_id().as_str()) == Some(ValueSource::CommandLine))
                .filter_map(|a| a.get_long().map(|l| format!("--{l}")))
                .collect(),
        )
    }

    /// Whether `flag` (`--iso`) was given.
    pub fn has(&self, flag: &str) -> bool {
        self.0.iter().any(|g| g == flag)
    }
}

/// One row of a command's table: `flags` apply only where `applies` holds
/// for the command's context `C`; given elsewhere, each is refused as
/// `INPUT: FLAG WHY`.
pub struct Rule<C> {
    pub flags: &'static [&'static str],
    pub applies: fn(&C) -> bool,
    pub why: &'static str,
}

/// A command's rows, and the flags that apply to every input and mode (in
/// groups, such as [`RAW`]).
pub struct Table<C: 'static> {
    pub rules: &'static [Rule<C>],
    pub everywhere: &'static [&'static [&'static str]],
}

impl<C> Table<C> {
    /// Refuses the first given flag (in the table's order) whose first
    /// failing row says it does not apply in `ctx`.
    pub fn check(&self, given: &Given, input: impl std::fmt::Display, ctx: &C) -> Result<()> {
        debug_assert!(
            given.0.iter().all(|g| COMMON.contains(&g.as_str())
                || self.everywhere.iter().any(|e| e.contains(&g.as_str()))
                || self.rules.iter().any(|r| r.flags.contains(&g.as_str()))),
            "{given:?}: a flag in no row of the table"
        );
        for r in self.rules {
            if (r.applies)(ctx) {
                continue;
            }
            if let Some(flag) = r.flags.iter().find(|f| given.has(f)) {
                return Err(user(format!("{input}: {flag} {}", r.why)));
            }
        }
        Ok(())
    }

    /// Every flag the table names.
    #[cfg(test)]
    pub(super) fn flags(&self) -> Vec<&'static str> {
        let mut v: Vec<&str> = self.everywhere.concat();
        v.extend(self.rules.iter().flat_map(|r| r.flags.iter().copied()));
        v
    }
}

/// The raw-volume flags ([`super::RawArgs`]).
pub const RAW: &[&str] = &[
    "--dims",
    "--dtype",
    "--spacing",
    "--origin",
    "--series",
    "--endian",
];

/// The flags of [`super::BackendArgs`].
pub const BACKEND: &[&str] = &["--backend", "--device"];

/// The flags of [`super::OutputArgs`].
pub const OUTPUT: &[&str] = &[
    "--format",
    "--splats",
    "--compress",
    "--ascii",
    "--sh-degree",
    "--color",
    "--colormap",
    "--up",
];

/// Flags every command takes (`-q`, `-v`, `--help`).
pub const COMMON: &[&str] = &["--quiet", "--verbose", "--help"];

#[cfg(test)]
mod tests {
    use super::*;

    /// The commands with a table, and every flag it names.
    fn tables() -> Vec<(&'static str, Vec<&'static str>)> {
        vec![
            ("render", super::super::render::APPLIES.flags()),
            ("mesh", super::super::mesh::APPLIES.flags()),
            ("extract", super::super::extract::APPLIES.flags()),
            ("synth", super::super::synth::APPLIES.flags()),
            ("info", super::super::info::APPLIES.flags()),
        ]
    }

    /// Every flag of a command with a table is in it, and the table names
    /// no flag the command lacks (a renamed flag would escape its check).
    #[test]
    fn every_flag_of_a_tabled_command_says_where_it_applies() {
        use clap::CommandFactory;
        let root = crate::Cli::command();
        for (name, named) in tables() {
            let cmd = root.find_subcommand(name).unwrap();
            let flags: Vec<String> = cmd
                .get_arguments()
                .filter_map(|a| a.get_long().map(|l| format!("--{l}")))
                .collect();
            let unnamed: Vec<&String> = flags
                .iter()
                .filter(|f| !named.contains(&f.as_str()) && !COMMON.contains(&f.as_str()))
                .collect();
            assert!(
                unnamed.is_empty(),
                "pss {name}: {unnamed:?} in no row of its table"
            );
            let stale: Vec<&&str> = named
                .iter()
                .filter(|n| !flags.iter().any(|f| f == *n))
                .collect();
            assert!(
                stale.is_empty(),
                "pss {name}: its table names {stale:?}, which it lacks"
            );
        }
    }
}
