//! Scenario loading: built-in scenarios, `base =` inheritance, and error messages that name the
//! file, the key and the reason.
//!
//! A scenario file is TOML. It may start with `base = "relative/path.toml"` (relative to the file
//! that says it) or `base = "paper-base"` (a built-in name). The base is loaded first
//! (recursively; a cycle is an error), then the derived file's tables are merged into it key by
//! key: a table merges into a table, any other value (arrays included) replaces the base's value.
//! The merged table is deserialized into [`Scenario`] (every struct has `deny_unknown_fields`), and
//! then checked semantically by building the flight configuration and the simulated world.
//!
//! Every error names the file that defines the offending key (the last file of the chain that
//! defines it; for a missing key, the file that was asked for), the key path and the reason.

use std::fmt;
use std::path::{Component, Path, PathBuf};

use deckland_flight::FlightCore;
use deckland_flight::core::FlightConfigError;
use deckland_flight::estimator::EstimatorConfigError;
use deckland_flight::phases::PhaseConfigError;
use deckland_flight::vision::DetectorConfig;
use deckland_world::runner::{RunError, World};
use deckland_world::scenario::Scenario;
use toml::{Table, Value};

/// Built-in configuration files, embedded in the binary: `(name, path in the repository,
/// contents)`. Files under `config/scenarios/` are complete scenarios; the others are bases
/// that scenarios inherit from.
pub const BUILTIN: &[(&str, &str, &str)] = &[
    (
        "paper-stationary",
        "config/scenarios/paper-stationary.toml",
        include_str!("../../config/scenarios/paper-stationary.toml"),
    ),
    (
        "paper-moving",
        "config/scenarios/paper-moving.toml",
        include_str!("../../config/scenarios/paper-moving.toml"),
    ),
    (
        "full-scale-ss4",
        "config/scenarios/full-scale-ss4.toml",
        include_str!("../../config/scenarios/full-scale-ss4.toml"),
    ),
    (
        "full-scale-commit",
        "config/scenarios/full-scale-commit.toml",
        include_str!("../../config/scenarios/full-scale-commit.toml"),
    ),
    (
        "paper-base",
        "config/paper-base.toml",
        include_str!("../../config/paper-base.toml"),
    ),
    (
        "full-scale-base",
        "config/full-scale-base.toml",
        include_str!("../../config/full-scale-base.toml"),
    ),
];

/// What a scenario's light layout cannot tell apart: a (near-)symmetry of the whole layout, or
/// of the pattern the estimator initialises from (`estimator.init_markers`), under a rotation.
pub fn layout_warnings(sc: &Scenario) -> Vec<String> {
    use deckland_flight::pose::{AMBIGUITY_SHARE, layout_ambiguity};
    let markers: Vec<nalgebra::Vector3<f64>> = sc
        .markers
        .iter()
        .map(|m| nalgebra::Vector3::from(*m))
        .collect();
    let pattern = sc
        .estimator
        .init_markers
        .unwrap_or(markers.len())
        .min(markers.len());
    let mut out = Vec::new();
    let mut check = |what: &str, m: &[nalgebra::Vector3<f64>]| {
        if let Some(a) = layout_ambiguity(m, AMBIGUITY_SHARE) {
            out.push(format!(
                "markers: {what} is {} under a rotation of {:.0}° about the deck's z axis \
                 (every light lands within {:.3} m, {:.0} % of the smallest spacing, of another): \
                 the deck's heading and pose are ambiguous; move a light to break the symmetry",
                if a.worst_miss < 1e-6 {
                    "symmetric"
                } else {
                    "nearly symmetric"
                },
                a.rotation_deg,
                a.worst_miss,
                100.0 * a.share_of_spacing
            ));
        }
    };
    check("the light layout", &markers);
    if pattern < markers.len() {
        check(
            "the initialisation pattern (estimator.init_markers)",
            &markers[..pattern],
        );
    }
    out
}

/// The scenario the CLI flies when none is given.
pub const DEFAULT_SCENARIO: &str = "paper-moving";

/// A built-in configuration file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Builtin {
    pub name: &'static str,
    pub path: &'static str,
    pub contents: &'static str,
}

impl Builtin {
    /// A complete scenario (as opposed to a base file).
    pub fn is_scenario(&self) -> bool {
        self.path.starts_with("config/scenarios/")
    }

    /// The scenario's `description` (or, for a base, its first comment line).
    pub fn description(&self) -> String {
        if let Ok(t) = self.contents.parse::<Table>()
            && let Some(Value::String(d)) = t.get("description")
        {
            return d.clone();
        }
        self.contents
            .lines()
            .find_map(|l| l.trim().strip_prefix('#').map(|c| c.trim().to_string()))
            .unwrap_or_default()
    }
}

/// Every built-in file, scenarios first.
pub fn builtins() -> impl Iterator<Item = Builtin> {
    BUILTIN.iter().map(|&(name, path, contents)| Builtin {
        name,
        path,
        contents,
    })
}

/// The built-in file called `name`.
pub fn builtin(name: &str) -> Option<Builtin> {
    builtins().find(|b| b.name == name)
}

fn builtin_by_path(path: &str) -> Option<Builtin> {
    builtins().find(|b| b.path == path)
}

/// Why a scenario could not be loaded. The `Display` text is the message for the user.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("`{0}` is neither a built-in scenario ({list}) nor a readable file", list = builtin_names())]
    NotFound(String),
    #[error("{file}: cannot read: {source}")]
    Read {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}:{line}:{column}: TOML syntax error: {message}")]
    Syntax {
        file: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{file}: `base`: {message}")]
    Base { file: String, message: String },
    /// The merged table does not deserialize into a [`Scenario`].
    #[error("{file}: key `{key}`: {reason}")]
    Key {
        file: String,
        key: String,
        reason: String,
    },
    /// The scenario deserialized but a value is out of range.
    #[error("{file}: section [{section}]: {reason}")]
    Invalid {
        file: String,
        section: String,
        reason: String,
    },
}

fn builtin_names() -> String {
    builtins()
        .filter(Builtin::is_scenario)
        .map(|b| b.name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Where one file of the chain came from.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Source {
    Builtin(Builtin),
    /// As named (for messages) and canonical (for the cycle check).
    File {
        shown: PathBuf,
        canonical: PathBuf,
    },
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::Builtin(b) => write!(f, "{} (built-in)", b.path),
            Source::File { shown, .. } => write!(f, "{}", shown.display()),
        }
    }
}

/// One parsed file of a chain, without its `base` key.
#[derive(Clone, Debug)]
struct Layer {
    file: String,
    /// The file's directory (`None` for a built-in), for paths it names.
    dir: Option<PathBuf>,
    table: Table,
}

/// A loaded scenario and the files it came from, base first.
#[derive(Clone, Debug)]
pub struct Loaded {
    pub scenario: Scenario,
    /// The `[supervision]` table of the actor application (defaults when absent).
    pub supervision: deckland_onboard::app::supervision::SupervisionConfig,
    /// The `[onboard]` table of `deckland fly` (defaults when absent); `gcs_key` resolved
    /// against the directory of the file that names it.
    pub onboard: deckland_onboard::app::onboard::OnboardConfig,
    pub files: Vec<String>,
    /// Retired keys the files still set (ignored, each with the file that sets it and why).
    pub warnings: Vec<String>,
}

/// Keys an older deckland read that the current one has no use for: accepted and ignored with a
/// warning, so that a configuration that flew before still loads (every other unknown key is an
/// error).
const RETIRED: &[(&str, &str, &str)] = &[(
    "estimator",
    "angular_acceleration",
    "the deck filter no longer takes an angular-acceleration input (its deck rates are states and \
     the gyro is not differenced); remove the key",
)];

/// Removes the retired keys from the merged table, one warning for each that was set.
fn drop_retired(chain: &[Layer], merged: &mut Table) -> Vec<String> {
    let mut warnings = Vec::new();
    for (section, key, why) in RETIRED {
        if let Some(Value::Table(t)) = merged.get_mut(*section)
            && t.remove(*key).is_some()
        {
            let file = file_defining(
                chain,
                &[Seg::Key(section.to_string()), Seg::Key(key.to_string())],
            );
            let w = format!("{file}: key `{section}.{key}` is retired and ignored: {why}");
            tracing::warn!("{w}");
            warnings.push(w);
        }
    }
    warnings
}

/// Loads a scenario: `arg` is a built-in name (`paper-moving`) or a path to a TOML file.
pub fn load_scenario(arg: &str) -> anyhow::Result<Scenario> {
    Ok(load(arg)?.scenario)
}

/// Like [`load_scenario`], keeping the list of files read.
/// The light detector's settings for `deckland detect`: a TOML file holding only a `[vision]`
/// table, or a scenario (file or built-in name) whose `[vision]` table is used.
pub fn load_vision(arg: &str) -> Result<DetectorConfig, ConfigError> {
    let path = Path::new(arg);
    if builtin(arg).is_none() && path.is_file() {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: arg.to_string(),
            source,
        })?;
        let table = parse_table(arg, &text)?;
        if table.keys().all(|k| k == "vision") {
            let v = table
                .get("vision")
                .cloned()
                .unwrap_or(Value::Table(Table::new()));
            let cfg: DetectorConfig =
                serde_path_to_error::deserialize(v).map_err(|e| ConfigError::Key {
                    file: arg.to_string(),
                    key: format!("vision.{}", e.path()),
                    reason: message(e.inner()),
                })?;
            cfg.validate().map_err(|reason| ConfigError::Invalid {
                file: arg.to_string(),
                section: "vision".into(),
                reason,
            })?;
            return Ok(cfg);
        }
    }
    Ok(load(arg)?.scenario.vision)
}

pub fn load(arg: &str) -> Result<Loaded, ConfigError> {
    let source = if let Some(b) = builtin(arg) {
        Source::Builtin(b)
    } else {
        file_source(Path::new(arg)).ok_or_else(|| ConfigError::NotFound(arg.to_string()))?
    };
    let mut stack = Vec::new();
    let chain = load_chain(source, &mut stack)?;
    let mut merged = Table::new();
    for layer in &chain {
        merge(&mut merged, layer.table.clone());
    }
    let supervision = match merged.remove("supervision") {
        None => Default::default(),
        Some(v) => {
            let file = file_defining(&chain, &[Seg::Key("supervision".to_string())]);
            let sup: deckland_onboard::app::supervision::SupervisionConfig =
                serde_path_to_error::deserialize(v).map_err(|e| ConfigError::Key {
                    file: file.clone(),
                    key: format!("supervision.{}", e.path()),
                    reason: message(e.inner()),
                })?;
            sup.validate().map_err(|reason| ConfigError::Invalid {
                file,
                section: "supervision".into(),
                reason,
            })?;
            sup
        }
    };
    let onboard = match merged.remove("onboard") {
        None => Default::default(),
        Some(v) => {
            let file = file_defining(&chain, &[Seg::Key("onboard".to_string())]);
            let mut cfg: deckland_onboard::app::onboard::OnboardConfig =
                serde_path_to_error::deserialize(v).map_err(|e| ConfigError::Key {
                    file: file.clone(),
                    key: format!("onboard.{}", e.path()),
                    reason: message(e.inner()),
                })?;
            cfg.validate().map_err(|reason| ConfigError::Invalid {
                file: file.clone(),
                section: "onboard".into(),
                reason,
            })?;
            if let Some(k) = &cfg.gcs_key
                && k.is_relative()
            {
                let key_file = file_defining(
                    &chain,
                    &[Seg::Key("onboard".into()), Seg::Key("gcs_key".into())],
                );
                let dir = chain
                    .iter()
                    .find(|l| l.file == key_file)
                    .and_then(|l| l.dir.clone());
                if let Some(d) = dir {
                    cfg.gcs_key = Some(d.join(k));
                }
            }
            cfg
        }
    };
    let warnings = drop_retired(&chain, &mut merged);
    let scenario = deserialize(&chain, merged)?;
    validate(&scenario, &chain)?;
    Ok(Loaded {
        scenario,
        supervision,
        onboard,
        files: chain.into_iter().map(|l| l.file).collect(),
        warnings,
    })
}

fn file_source(path: &Path) -> Option<Source> {
    let canonical = path.canonicalize().ok()?;
    canonical.is_file().then(|| Source::File {
        shown: normalize(path),
        canonical,
    })
}

/// Removes `.` and `dir/..` without touching the file system.
fn normalize(path: &Path) -> PathBuf {
    let mut out: Vec<Component> = Vec::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.last(), Some(Component::Normal(_))) => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    if out.is_empty() {
        PathBuf::from(".")
    } else {
        out.iter().collect()
    }
}

fn read(source: &Source) -> Result<String, ConfigError> {
    match source {
        Source::Builtin(b) => Ok(b.contents.to_string()),
        Source::File { canonical, .. } => {
            std::fs::read_to_string(canonical).map_err(|e| ConfigError::Read {
                file: source.to_string(),
                source: e,
            })
        }
    }
}

/// 1-based line and column of a byte offset.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Parses TOML text; a syntax error names `file:line:column`.
fn parse_table(file: &str, text: &str) -> Result<Table, ConfigError> {
    text.parse().map_err(|e: toml::de::Error| {
        let (line, column) = e.span().map_or((1, 1), |s| line_column(text, s.start));
        ConfigError::Syntax {
            file: file.to_string(),
            line,
            column,
            message: message(&e),
        }
    })
}

/// Loads `source` and its bases, base first.
fn load_chain(source: Source, stack: &mut Vec<Source>) -> Result<Vec<Layer>, ConfigError> {
    let file = source.to_string();
    let text = read(&source)?;
    let mut table = parse_table(&file, &text)?;
    let base = table.remove("base");
    stack.push(source.clone());
    let mut chain = match base {
        None => Vec::new(),
        Some(Value::String(name)) => {
            let base = resolve_base(&source, &name).map_err(|message| ConfigError::Base {
                file: file.clone(),
                message,
            })?;
            if let Some(i) = stack.iter().position(|s| same(s, &base)) {
                let cycle: Vec<String> = stack[i..]
                    .iter()
                    .chain([&base])
                    .map(|s| s.to_string())
                    .collect();
                return Err(ConfigError::Base {
                    file,
                    message: format!("inheritance cycle: {}", cycle.join(" -> ")),
                });
            }
            load_chain(base, stack)?
        }
        Some(other) => {
            return Err(ConfigError::Base {
                file,
                message: format!(
                    "must be a string (a path relative to this file, or a built-in name), got {}",
                    other.type_str()
                ),
            });
        }
    };
    stack.pop();
    let dir = match &source {
        Source::File { canonical, .. } => canonical.parent().map(Path::to_path_buf),
        Source::Builtin(_) => None,
    };
    chain.push(Layer { file, dir, table });
    Ok(chain)
}

fn same(a: &Source, b: &Source) -> bool {
    match (a, b) {
        (Source::Builtin(a), Source::Builtin(b)) => a.path == b.path,
        (Source::File { canonical: a, .. }, Source::File { canonical: b, .. }) => a == b,
        _ => false,
    }
}

/// The file that `base = name` in `from` refers to.
fn resolve_base(from: &Source, name: &str) -> Result<Source, String> {
    if let Some(b) = builtin(name) {
        return Ok(Source::Builtin(b));
    }
    match from {
        Source::Builtin(b) => {
            let dir = Path::new(b.path).parent().unwrap_or(Path::new(""));
            let path = normalize(&dir.join(name));
            let path = path.to_string_lossy();
            builtin_by_path(&path)
                .map(Source::Builtin)
                .ok_or_else(|| format!("`{name}` ({path}) is not a built-in file"))
        }
        Source::File { canonical, .. } => {
            // Relative to the directory of the file as found (symlinks resolved).
            let dir = canonical.parent().unwrap_or(Path::new("/"));
            let path = dir.join(name);
            file_source(&path).ok_or_else(|| {
                format!(
                    "`{name}` is neither a built-in name ({}) nor a readable file ({})",
                    builtins().map(|b| b.name).collect::<Vec<_>>().join(", "),
                    normalize(&path).display()
                )
            })
        }
    }
}

/// Merges `over` into `base`: tables merge key by key, anything else replaces.
fn merge(base: &mut Table, over: Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(Value::Table(b)), Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// One step of a key path.
#[derive(Clone, Debug, PartialEq)]
enum Seg {
    Key(String),
    Index(usize),
}

fn show_path(segs: &[Seg]) -> String {
    let mut s = String::new();
    for seg in segs {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

fn defines(table: &Table, segs: &[Seg]) -> bool {
    let Some((Seg::Key(first), rest)) = segs.split_first() else {
        return false;
    };
    let mut v = match table.get(first) {
        Some(v) => v,
        None => return false,
    };
    for seg in rest {
        v = match (seg, v) {
            (Seg::Key(k), Value::Table(t)) => match t.get(k) {
                Some(v) => v,
                None => return false,
            },
            (Seg::Index(i), Value::Array(a)) => match a.get(*i) {
                Some(v) => v,
                None => return false,
            },
            _ => return false,
        };
    }
    true
}

/// The last file of the chain that defines `segs`, else the last that defines its longest
/// defined prefix, else the top file.
fn file_defining(chain: &[Layer], segs: &[Seg]) -> String {
    for n in (1..=segs.len()).rev() {
        if let Some(l) = chain.iter().rev().find(|l| defines(&l.table, &segs[..n])) {
            return l.file.clone();
        }
    }
    top_file(chain)
}

fn top_file(chain: &[Layer]) -> String {
    chain.last().map(|l| l.file.clone()).unwrap_or_default()
}

/// The name inside the first pair of backticks after `prefix`, when `reason` starts with it.
fn backticked_after<'a>(reason: &'a str, prefix: &str) -> Option<&'a str> {
    let rest = reason.strip_prefix(prefix)?.strip_prefix('`')?;
    rest.split('`').next()
}

fn segments(path: &serde_path_to_error::Path) -> Vec<Seg> {
    path.iter()
        .map_while(|s| match s {
            serde_path_to_error::Segment::Seq { index } => Some(Seg::Index(*index)),
            serde_path_to_error::Segment::Map { key }
            | serde_path_to_error::Segment::Enum { variant: key } => Some(Seg::Key(key.clone())),
            _ => None,
        })
        .collect()
}

fn message(e: &toml::de::Error) -> String {
    e.message().trim().replace('\n', ", ")
}

/// serde reports an error inside the internally tagged `deck` at `deck`; deserializing the
/// variant's own struct finds the key inside it.
fn refine_deck(deck: Option<&Value>) -> Option<(Vec<Seg>, String)> {
    use deckland_world::deck::{IrregularSeaConfig, StationaryDeckConfig, StewartConfig};
    let mut t = deck?.as_table()?.clone();
    let kind = t.remove("kind")?;
    let v = Value::Table(t);
    let e = match kind.as_str()? {
        "stationary" => serde_path_to_error::deserialize::<_, StationaryDeckConfig>(v).err(),
        "stewart" => serde_path_to_error::deserialize::<_, StewartConfig>(v).err(),
        "irregular-sea" => serde_path_to_error::deserialize::<_, IrregularSeaConfig>(v).err(),
        _ => None,
    }?;
    let mut segs = vec![Seg::Key("deck".to_string())];
    segs.extend(segments(e.path()));
    Some((segs, message(e.inner())))
}

fn deserialize(chain: &[Layer], merged: Table) -> Result<Scenario, ConfigError> {
    let deck = merged.get("deck").cloned();
    serde_path_to_error::deserialize(Value::Table(merged)).map_err(|e| {
        let mut reason = message(e.inner());
        let mut segs = segments(e.path());
        if segs == [Seg::Key("deck".to_string())]
            && let Some((s, r)) = refine_deck(deck.as_ref())
        {
            (segs, reason) = (s, r);
        }
        let missing = backticked_after(&reason, "missing field ");
        let unknown = backticked_after(&reason, "unknown field ");
        if let Some(k) = missing.or(unknown)
            && segs.last() != Some(&Seg::Key(k.to_string()))
        {
            segs.push(Seg::Key(k.to_string()));
        }
        let file = if missing.is_some() {
            top_file(chain)
        } else {
            file_defining(chain, &segs)
        };
        let key = if segs.is_empty() {
            ".".to_string()
        } else {
            show_path(&segs)
        };
        ConfigError::Key { file, key, reason }
    })
}

/// Top-level sections of a scenario, for naming the section of a semantic error.
const SECTIONS: &[&str] = &[
    "sim",
    "clutter",
    "start",
    "criteria",
    "deck",
    "deck_half_size",
    "markers",
    "vehicle",
    "wind",
    "imu",
    "camera",
    "render",
    "vision",
    "estimator",
    "guidance",
    "control",
    "phases",
];

/// A semantic error: the section, the key (dotted, for finding the file) and the reason.
struct Semantic {
    section: &'static str,
    key: String,
    reason: String,
}

impl Semantic {
    /// `field` as the models name it: a full dotted key (`vehicle.mass`), a key inside `section`
    /// (`sigma_bearing`), or a key under a variant name (`stewart.position` in `deck`).
    fn new(section: &'static str, field: Option<&str>, reason: String) -> Self {
        let key = match field {
            None => section.to_string(),
            Some(f) => match f.split_once('.') {
                Some((first, _)) if SECTIONS.contains(&first) => f.to_string(),
                Some((_, rest)) => format!("{section}.{rest}"),
                None if SECTIONS.contains(&f) => f.to_string(),
                None => format!("{section}.{f}"),
            },
        };
        let section = SECTIONS
            .iter()
            .copied()
            .find(|s| key.split('.').next() == Some(s))
            .unwrap_or(section);
        Semantic {
            section,
            key,
            reason,
        }
    }

    fn into_error(self, chain: &[Layer]) -> ConfigError {
        let mut merged = Table::new();
        for l in chain {
            merge(&mut merged, l.table.clone());
        }
        let mut segs: Vec<Seg> = self
            .key
            .split('.')
            .map(|k| Seg::Key(k.to_string()))
            .collect();
        // A field the models attribute to one section but that lives in another
        // (the controller checks `mass`, which is `vehicle.mass`).
        if !defines(&merged, &segs)
            && let Some(leaf) = segs.last().cloned()
        {
            let elsewhere: Vec<&str> = SECTIONS
                .iter()
                .copied()
                .filter(|s| defines(&merged, &[Seg::Key(s.to_string()), leaf.clone()]))
                .collect();
            if let [s] = elsewhere[..] {
                segs = vec![Seg::Key(s.to_string()), leaf];
            }
        }
        ConfigError::Invalid {
            file: file_defining(chain, &segs),
            section: match &segs[0] {
                Seg::Key(k) => k.clone(),
                Seg::Index(_) => self.section.to_string(),
            },
            reason: self.reason,
        }
    }
}

/// The first backticked word of a message (the models' errors quote the field so).
fn quoted_field(msg: &str) -> Option<&str> {
    let mut parts = msg.split('`');
    parts.next()?;
    parts.next().filter(|f| !f.is_empty() && !f.contains(' '))
}

/// The section (and key) of a flight configuration error; the reason is the innermost message,
/// since the section is named anyway.
fn flight_error(e: &FlightConfigError) -> Semantic {
    match e {
        FlightConfigError::Estimator(m @ EstimatorConfigError::MarkerCount(_)) => {
            Semantic::new("markers", None, m.to_string())
        }
        FlightConfigError::Markers => Semantic::new("markers", None, e.to_string()),
        FlightConfigError::Estimator(m @ EstimatorConfigError::Invalid(field, _)) => {
            Semantic::new("estimator", Some(field), m.to_string())
        }
        FlightConfigError::Phases(PhaseConfigError::Guidance(g)) => {
            Semantic::new("guidance", Some(g.field), g.to_string())
        }
        FlightConfigError::Phases(p @ PhaseConfigError::Invalid(field, _)) => {
            Semantic::new("phases", Some(field), p.to_string())
        }
        FlightConfigError::Control(c) => Semantic::new("control", Some(c.field), c.to_string()),
    }
}

fn run_error(e: &RunError) -> Semantic {
    let reason = e.to_string();
    match e {
        RunError::Flight(f) => flight_error(f),
        RunError::Deck(msg) => Semantic::new("deck", quoted_field(msg), reason),
        RunError::Invalid(msg) => match quoted_field(msg) {
            Some(f) => {
                let first = f.split('.').next().unwrap_or(f);
                let section = SECTIONS
                    .iter()
                    .copied()
                    .find(|s| *s == first)
                    .unwrap_or("sim");
                Semantic::new(section, Some(f), reason)
            }
            None => Semantic::new("sim", None, reason),
        },
    }
}

/// Semantic checks: the world models' own validation, the flight configuration and the world.
fn validate(scenario: &Scenario, chain: &[Layer]) -> Result<(), ConfigError> {
    let world_checks = [
        ("vehicle", scenario.vehicle.validate()),
        ("wind", scenario.wind.validate()),
        ("imu", scenario.imu.validate()),
        ("baro", scenario.baro.validate()),
        ("camera", scenario.camera.validate()),
        ("render", scenario.render.validate()),
        ("clutter", scenario.clutter.validate()),
        ("sim", scenario.validate_sim()),
    ];
    for (section, r) in world_checks {
        if let Err(e) = r {
            return Err(Semantic::new(section, Some(e.field), e.to_string()).into_error(chain));
        }
    }
    if let Err(reason) = scenario.vision.validate() {
        let key = reason.split(' ').next().unwrap_or("vision");
        return Err(Semantic::new("vision", Some(key), reason.clone()).into_error(chain));
    }
    FlightCore::new(&scenario.flight_config()).map_err(|e| flight_error(&e).into_error(chain))?;
    World::new(scenario, 0).map_err(|e| run_error(&e).into_error(chain))?;
    Ok(())
}

/// What the onboard application flies with, from a scenario: its flight configuration, camera
/// calibration, tracker and detector, and the vehicle's mass.
pub fn flight_setup(sc: &Scenario) -> deckland_onboard::app::onboard::FlightSetup {
    let tracker = sc.bearing_tracker();
    deckland_onboard::app::onboard::FlightSetup {
        name: sc.name.clone(),
        flight: sc.flight_config(),
        intrinsics: sc.intrinsics(),
        tracker_gate: tracker.gate,
        tracker_max_dt: tracker.max_dt,
        detector: sc.vision,
        vehicle_mass_kg: sc.vehicle.mass,
        imu_rate_hz: sc.imu.rate_hz,
        camera_latency_s: sc.camera.latency_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU32, Ordering};

    /// A fresh directory under the system temp dir.
    fn tmp_dir() -> PathBuf {
        static N: AtomicU32 = AtomicU32::new(0);
        let d = std::env::temp_dir().join(format!(
            "deckland-config-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write(dir: &Path, name: &str, text: &str) -> String {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_string_lossy().into_owned()
    }

    /// A complete scenario as one self-contained file (the paper base flattened).
    fn full_base(dir: &Path) -> String {
        write(dir, "base.toml", "base = \"paper-stationary\"\n")
    }

    fn err(arg: &str) -> String {
        load(arg).expect_err("should fail").to_string()
    }

    #[test]
    fn onboard_table_is_checked_and_its_key_path_resolved() {
        let d = tmp_dir();
        let f = write(
            &d,
            "fly.toml",
            "base = \"paper-moving\"\n[onboard]\ngcs_key = \"keys/gcs.key\"\nhover_thrust = 0.4\n",
        );
        let l = load(&f).unwrap();
        assert_eq!(l.onboard.hover_thrust, 0.4);
        let k = l.onboard.gcs_key.unwrap();
        assert!(
            k.ends_with("keys/gcs.key") && k.is_absolute(),
            "{}",
            k.display()
        );
        let bad = write(
            &d,
            "bad.toml",
            "base = \"paper-moving\"\n[onboard]\nautopilt = \"x\"\n",
        );
        let e = err(&bad);
        assert!(
            e.contains("bad.toml") && e.contains("onboard.autopilt"),
            "{e}"
        );
        let bad = write(
            &d,
            "bad2.toml",
            "base = \"paper-moving\"\n[onboard]\nautopilot = \"tcp:1.2.3.4:5\"\n",
        );
        let e = err(&bad);
        assert!(
            e.contains("bad2.toml") && e.contains("onboard.autopilot"),
            "{e}"
        );
    }

    #[test]
    fn every_builtin_scenario_loads() {
        let mut n = 0;
        for b in builtins().filter(Builtin::is_scenario) {
            let l = load(b.name).unwrap_or_else(|e| panic!("{}: {e}", b.name));
            assert!(!l.scenario.name.is_empty(), "{}", b.name);
            n += 1;
        }
        assert_eq!(n, 4);
        for b in builtins() {
            assert!(builtin_by_path(b.path).is_some());
            b.contents
                .parse::<Table>()
                .unwrap_or_else(|e| panic!("{}: {e}", b.path));
        }
    }

    #[test]
    fn unknown_key_names_file_key_and_reason() {
        let d = tmp_dir();
        full_base(&d);
        let f = write(
            &d,
            "typo.toml",
            "base = \"base.toml\"\n[estimator]\nsigam = 0.01\n",
        );
        let m = err(&f);
        assert!(m.contains(&f), "{m}");
        assert!(m.contains("estimator.sigam"), "{m}");
        assert!(m.contains("unknown field"), "{m}");
    }

    /// Why: a configuration that flew with the 12-state filter must still load (its retired
    /// key ignored with a warning that names the file; the bias and gyro terms it lacks take the
    /// built-in IMU's values), while a misspelled key stays an error. What: the paper base as it
    /// was before the filter gained its bias state.
    #[test]
    fn a_retired_key_loads_with_a_warning_and_new_keys_default() {
        let d = tmp_dir();
        let base = builtins()
            .find(|b| b.path == "config/paper-base.toml")
            .unwrap();
        let mut section = "";
        let mut old = String::new();
        for l in base.contents.lines() {
            if l.starts_with('[') {
                section = l;
            }
            let added = ["init_sigma_accel_bias", "accel_bias_walk", "sigma_gyro"];
            if section == "[estimator]" && added.iter().any(|k| l.starts_with(k)) {
                continue;
            }
            old.push_str(l);
            old.push('\n');
            if l == "[estimator]" {
                old.push_str("angular_acceleration = { gyro-difference = { tau = 0.02 } }\n");
            }
        }
        write(&d, "old-base.toml", &old);
        let moving = builtin("paper-moving").unwrap().contents;
        let moving = moving.replace("base = \"../paper-base.toml\"", "base = \"old-base.toml\"");
        assert!(moving.contains("old-base.toml"));
        let f = write(&d, "old-moving.toml", &moving);
        let l = load(&f).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(l.warnings.len(), 1, "{:?}", l.warnings);
        assert!(
            l.warnings[0].contains("old-base.toml")
                && l.warnings[0].contains("estimator.angular_acceleration"),
            "{:?}",
            l.warnings
        );
        let now = load("paper-moving").unwrap().scenario.estimator;
        let e = &l.scenario.estimator;
        assert_eq!(
            (e.init_sigma_accel_bias, e.accel_bias_walk, e.sigma_gyro),
            (
                now.init_sigma_accel_bias,
                now.accel_bias_walk,
                now.sigma_gyro
            )
        );
        assert!(load("paper-moving").unwrap().warnings.is_empty());
    }

    #[test]
    fn unknown_key_in_deck_names_the_key() {
        let d = tmp_dir();
        let f = write(
            &d,
            "deck.toml",
            "base = \"paper-moving\"\n[deck]\nsurgee = 1.0\n",
        );
        let m = err(&f);
        assert!(
            m.contains(&f) && m.contains("deck.surgee") && m.contains("unknown field"),
            "{m}"
        );
        // A wrong type inside the tagged deck names the key inside it.
        let f = write(
            &d,
            "deck2.toml",
            "base = \"paper-moving\"\n[deck.roll]\namplitude_deg = \"x\"\n",
        );
        let m = err(&f);
        assert!(
            m.contains(&f) && m.contains("`deck.roll.amplitude_deg`") && m.contains("invalid type"),
            "{m}"
        );
        let f = write(
            &d,
            "deck3.toml",
            "base = \"paper-moving\"\n[deck]\nkind = \"stewrt\"\n",
        );
        let m = err(&f);
        assert!(
            m.contains(&f) && m.contains("`deck.kind`") && m.contains("unknown variant"),
            "{m}"
        );
    }

    #[test]
    fn unknown_top_level_key() {
        let d = tmp_dir();
        let f = write(&d, "top.toml", "base = \"paper-moving\"\nnmae = \"x\"\n");
        let m = err(&f);
        assert!(
            m.contains(&f) && m.contains("`nmae`") && m.contains("unknown field"),
            "{m}"
        );
    }

    #[test]
    fn wrong_type_names_file_key_and_reason() {
        let d = tmp_dir();
        full_base(&d);
        let f = write(
            &d,
            "type.toml",
            "base = \"base.toml\"\n[estimator]\nsigma_bearing = \"small\"\n",
        );
        let m = err(&f);
        assert!(m.contains(&f), "{m}");
        assert!(m.contains("estimator.sigma_bearing"), "{m}");
        assert!(m.contains("invalid type: string"), "{m}");
        assert!(m.contains("expected f64"), "{m}");
    }

    #[test]
    fn error_names_the_base_file_that_defines_the_key() {
        let d = tmp_dir();
        let b = write(
            &d,
            "mid.toml",
            "base = \"paper-moving\"\n[estimator]\nsigma_bearing = [1]\n",
        );
        let f = write(
            &d,
            "top.toml",
            "base = \"mid.toml\"\n[sim]\nduration = 20.0\n",
        );
        let m = err(&f);
        assert!(m.starts_with(&b), "{m}");
        assert!(m.contains("estimator.sigma_bearing"), "{m}");
    }

    #[test]
    fn missing_key_names_the_top_file() {
        // A file with no base and one section: everything else is missing.
        let d = tmp_dir();
        let f = write(&d, "short.toml", "name = \"x\"\n");
        let m = err(&f);
        assert!(m.contains(&f) && m.contains("missing field"), "{m}");
    }

    #[test]
    fn base_override_works() {
        let d = tmp_dir();
        let f = write(
            &d,
            "over.toml",
            "base = \"paper-moving\"\nname = \"overridden\"\nmarkers = [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [-0.1, 0.0, 0.0], [0.0, -0.1, 0.0]]\n[sim]\nduration = 12.5\n",
        );
        let base = load("paper-moving").unwrap().scenario;
        let l = load(&f).unwrap();
        let s = l.scenario;
        assert_eq!(s.name, "overridden");
        assert_eq!(s.sim.duration, 12.5);
        // Arrays replace; untouched keys of a merged table keep the base's value.
        assert_eq!(s.markers.len(), 4);
        assert_eq!(s.markers[0], [0.1, 0.0, 0.0]);
        assert_eq!(s.sim.physics_dt, base.sim.physics_dt);
        assert_eq!(s.estimator, base.estimator);
        assert_eq!(l.files.last().unwrap(), &f);
        assert!(l.files.len() >= 2);
    }

    #[test]
    fn relative_base_and_chain() {
        let d = tmp_dir();
        std::fs::create_dir_all(d.join("sub")).unwrap();
        write(
            &d,
            "a.toml",
            "base = \"paper-stationary\"\n[sim]\nduration = 11.0\n",
        );
        let f = write(&d, "sub/b.toml", "base = \"../a.toml\"\nname = \"b\"\n");
        let s = load(&f).unwrap().scenario;
        assert_eq!((s.name.as_str(), s.sim.duration), ("b", 11.0));
    }

    #[test]
    fn base_cycle_is_an_error() {
        let d = tmp_dir();
        write(&d, "x.toml", "base = \"y.toml\"\n");
        let y = write(&d, "y.toml", "base = \"x.toml\"\n");
        let m = err(&y);
        assert!(m.contains("cycle"), "{m}");
        let s = write(&d, "self.toml", "base = \"self.toml\"\n");
        assert!(err(&s).contains("cycle"));
    }

    #[test]
    fn missing_base_and_bad_base_type() {
        let d = tmp_dir();
        let f = write(&d, "nob.toml", "base = \"nowhere.toml\"\n");
        let m = err(&f);
        assert!(m.contains(&f) && m.contains("nowhere.toml"), "{m}");
        let f = write(&d, "num.toml", "base = 3\n");
        assert!(err(&f).contains("must be a string"));
    }

    #[test]
    fn syntax_error_names_file_and_line() {
        let d = tmp_dir();
        let f = write(&d, "syntax.toml", "name = \"x\"\n\n[sim\nduration = 1\n");
        let m = err(&f);
        assert!(m.starts_with(&format!("{f}:3:")), "{m}");
        assert!(m.contains("TOML syntax error"), "{m}");
    }

    #[test]
    fn semantic_error_names_file_and_section() {
        let d = tmp_dir();
        let f = write(
            &d,
            "neg.toml",
            "base = \"paper-moving\"\n[estimator]\nsigma_bearing = -1.0\n",
        );
        let m = err(&f);
        assert!(
            m.contains(&f) && m.contains("[estimator]") && m.contains("sigma_bearing"),
            "{m}"
        );
        let f = write(
            &d,
            "mass.toml",
            "base = \"paper-moving\"\n[vehicle]\nmass = -1.0\n",
        );
        let m = err(&f);
        assert!(
            m.contains(&f) && m.contains("[vehicle]") && m.contains("mass"),
            "{m}"
        );
        let f = write(
            &d,
            "few.toml",
            "base = \"paper-moving\"\nmarkers = [[0.1, 0.0, 0.0]]\n",
        );
        let m = err(&f);
        assert!(m.contains(&f) && m.contains("[markers]"), "{m}");
    }

    #[test]
    fn not_found() {
        let m = err("no-such-scenario");
        assert!(
            m.contains("no-such-scenario") && m.contains("paper-moving"),
            "{m}"
        );
    }

    #[test]
    fn helpers() {
        assert_eq!(
            normalize(Path::new("a/./b/../c.toml")),
            PathBuf::from("a/c.toml")
        );
        assert_eq!(
            normalize(Path::new("../x.toml")),
            PathBuf::from("../x.toml")
        );
        assert_eq!(line_column("ab\ncd\nef", 4), (2, 2));
        assert_eq!(line_column("", 0), (1, 1));
        assert_eq!(
            quoted_field("invalid config: `stewart.position` = NaN: x"),
            Some("stewart.position")
        );
        let s = Semantic::new("deck", Some("stewart.surge.period"), String::new());
        assert_eq!((s.section, s.key.as_str()), ("deck", "deck.surge.period"));
        let s = Semantic::new("camera", Some("camera.intrinsics.fx"), String::new());
        assert_eq!(s.key, "camera.intrinsics.fx");
        let s = Semantic::new("guidance", Some("t_g"), String::new());
        assert_eq!(s.key, "guidance.t_g");
    }
}
