//! `kincal fixture ...`: look at and write measurement set-ups.

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use kincal::io::{self, FixtureFile};

use super::inputs::{FixtureArgs, check_outputs, emit, load_fixture, require_suffix};

#[derive(Subcommand)]
pub enum FixtureCommand {
    /// Print a fixture (built-in "paper" or a TOML file) as fixture TOML.
    Show {
        #[command(flatten)]
        fixture: FixtureArgs,
    },
    /// Write a fixture as fixture TOML, to edit for a real cell (atomically; never over the input).
    Convert {
        #[command(flatten)]
        fixture: FixtureArgs,
        /// Output TOML file.
        #[arg(short, long = "out", visible_alias = "output")]
        output: PathBuf,
    },
}

fn as_file(args: &FixtureArgs) -> Result<(FixtureFile, Option<PathBuf>)> {
    let loaded = load_fixture(args)?;
    Ok((
        FixtureFile {
            fixture: loaded.fixture,
            sigmas: loaded.sigmas,
            root_in_world: loaded.root_in_world,
            stations: loaded.stations,
        },
        loaded.path,
    ))
}

pub fn run(cmd: FixtureCommand) -> Result<()> {
    match cmd {
        FixtureCommand::Show { fixture } => emit(&io::fixture_to_toml(&as_file(&fixture)?.0)),
        FixtureCommand::Convert { fixture, output } => {
            require_suffix("-o", &output, &["toml"], "fixture TOML")?;
            let (file, input) = as_file(&fixture)?;
            check_outputs(&[output.as_path()], &input.into_iter().collect::<Vec<_>>())?;
            io::save_fixture(&output, &file)?;
            eprintln!("wrote {}", output.display());
            Ok(())
        }
    }
}
