//! One module per subcommand.

pub mod allometry;
pub mod branches;
pub mod canopy;
pub mod compare;
pub mod convert;
pub mod demo;
pub mod eval;
pub mod ground;
pub mod info;
pub mod inventory;
pub mod locate;
pub mod scan2d;
pub mod simulate;

/// Two finite numbers `a,b` (a point or a range) from an option's value.
pub fn pair(s: &str, what: &str) -> anyhow::Result<(f64, f64)> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("{what}: expected two numbers a,b, got '{s}'"))?;
    if v.len() != 2 || !v.iter().all(|x| x.is_finite()) {
        anyhow::bail!("{what}: expected two finite numbers a,b, got '{s}'");
    }
    Ok((v[0], v[1]))
}

/// What every subcommand is told about the session.
pub struct Ctx {
    pub quiet: bool,
}

impl Ctx {
    pub fn progress(&self) -> crate::progress::Bar {
        crate::progress::Bar::new(self.quiet)
    }

    /// A human summary line on stderr (silent with `-q`).
    pub fn say(&self, msg: impl AsRef<str>) {
        if !self.quiet {
            eprintln!("{}", msg.as_ref());
        }
    }
}

/// Flags every command that reads point files shares.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct InputArgs {
    /// Column names of a text input, in order, e.g. `x,y,z,intensity` (`_` skips a column);
    /// overrides the file's header line.
    #[arg(long, value_delimiter = ',')]
    pub columns: Option<Vec<String>>,
    /// Field delimiter of a text input (`,` `;` `tab` `space`); found from the data by default.
    #[arg(long)]
    pub delimiter: Option<String>,
}

impl InputArgs {
    pub fn read_options(&self) -> anyhow::Result<cambium::io::ReadOptions> {
        let delimiter = match self.delimiter.as_deref() {
            None => None,
            Some("tab" | "\\t") => Some(b'\t'),
            Some("space" | " ") => Some(b' '),
            Some(s) if s.len() == 1 => Some(s.as_bytes()[0]),
            Some(s) => {
                anyhow::bail!("--delimiter: expected one character, 'tab' or 'space', got '{s}'")
            }
        };
        Ok(cambium::io::ReadOptions {
            text: cambium::io::xyz::TextOptions {
                columns: self.columns.clone(),
                delimiter,
            },
            fields: cambium::io::Fields::ALL,
        })
    }
}

/// Writes a raster as GeoTIFF with the cloud's CRS and says so (`what`: "DTM", "CHM").
pub fn write_raster(
    mut r: cambium::raster::Raster,
    crs: &Option<cambium::Crs>,
    path: &std::path::Path,
    what: &str,
    ctx: &Ctx,
) -> anyhow::Result<()> {
    r.crs = crs.clone();
    cambium::io::geotiff::write(&r, path)?;
    ctx.say(format!(
        "wrote a {} × {} {what} at {} m to {}",
        r.nx,
        r.ny,
        r.res,
        path.display()
    ));
    Ok(())
}
