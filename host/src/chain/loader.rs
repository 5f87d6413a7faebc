//! Provides plugin discovery and loading.
//!
//! Each stage library is loaded with `lib_header_from_path` + `init_root_module`, never with
//! `RootModule::load_from_file`: the latter caches one module per root-module type, so the second
//! stage loaded would silently be the first. Libraries are never unloaded.

use std::path::{Path, PathBuf};

use abi_stable::library::{lib_header_from_path, LibraryError};
use tessera_sdk::abi::{
    AovSpec, ExamplesExport, Manifest, ParamRange, ParamValue, PluginExample, StageKind,
    StageModule_Ref, Value, ABI_VERSION, EXAMPLES_SYMBOL,
};

/// Why a plugin could not be found or loaded. One line naming the library.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct LoadError {
    /// The library path (or the name asked for).
    pub path: String,
    /// The cause.
    pub message: String,
}

/// A loaded plugin library.
#[derive(Clone)]
pub struct Plugin {
    /// Where it was loaded from.
    pub path: PathBuf,
    /// Its root module.
    pub module: StageModule_Ref,
    /// Its manifest.
    pub manifest: Manifest,
    /// Ranges of its numeric parameters (none from a plugin older than sdk 0.1.1).
    pub ranges: Vec<ParamRange>,
    /// The AOVs its stage fills (none from a plugin older than sdk 0.1.1).
    pub aovs: Vec<AovSpec>,
    /// Its documented command lines (none from a plugin older than sdk 0.1.2).
    pub examples: Vec<PluginExample>,
    /// The tessera-sdk version it was built against (its library header's).
    pub sdk_version: String,
}

impl Plugin {
    /// The declared range of parameter `name`, if any.
    pub fn range(&self, name: &str) -> Option<&ParamRange> {
        self.ranges.iter().find(|r| r.name.as_str() == name)
    }

    /// Checks parameter values against the declared ranges, before the stage is created: one
    /// line naming the plugin, its slot, the parameter and the range.
    pub fn check_ranges(&self, slot: StageKind, values: &[ParamValue]) -> Result<(), String> {
        for v in values {
            let Some(r) = self.range(v.name.as_str()) else {
                continue;
            };
            let x = match v.value {
                Value::Float(x) => x,
                Value::Int(i) => i as f64,
                _ => continue,
            };
            if !(r.min..=r.max).contains(&x) {
                return Err(format!(
                    "{} ({}): parameter `{}` = {} is outside its range [{}, {}]",
                    self.manifest.name,
                    slot.cli_name(),
                    v.name,
                    v.value,
                    r.min,
                    r.max
                ));
            }
        }
        Ok(())
    }
}

/// Checks what a plugin declares beside its manifest: every range names a numeric parameter
/// whose default lies inside it, every AOV has 1..=4 channels, a valid name and, if it names
/// its channels, one name per channel.
fn check_declarations(
    manifest: &Manifest,
    ranges: &[ParamRange],
    aovs: &[AovSpec],
) -> Result<(), String> {
    for r in ranges {
        let spec = manifest
            .params
            .iter()
            .find(|p| p.name == r.name)
            .ok_or_else(|| format!("declares a range for unknown parameter `{}`", r.name))?;
        let default = match spec.default {
            Value::Float(v) => v,
            Value::Int(v) => v as f64,
            _ => {
                return Err(format!(
                    "declares a range for non-numeric parameter `{}`",
                    r.name
                ))
            }
        };
        if r.min.is_nan() || r.max.is_nan() || r.min > r.max || !(r.min..=r.max).contains(&default)
        {
            return Err(format!(
                "parameter `{}`: default {} is not inside its range [{}, {}]",
                r.name, spec.default, r.min, r.max
            ));
        }
    }
    for (i, a) in aovs.iter().enumerate() {
        let valid_name = !a.name.is_empty()
            && a.name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
        if !valid_name {
            return Err(format!("AOV {i} has an invalid name `{}`", a.name));
        }
        if !(1..=4).contains(&a.channels) {
            return Err(format!(
                "AOV `{}` has {} channels (1 to 4 allowed)",
                a.name, a.channels
            ));
        }
        if !a.channel_names.is_empty() && a.channel_names.len() != a.channels as usize {
            return Err(format!(
                "AOV `{}` names {} channels but has {}",
                a.name,
                a.channel_names.len(),
                a.channels
            ));
        }
        if aovs[..i].iter().any(|b| b.name == a.name) {
            return Err(format!("AOV `{}` is declared twice", a.name));
        }
    }
    Ok(())
}

fn library_error(path: &Path, e: &LibraryError) -> String {
    match e {
        LibraryError::OpenError { err, .. } => {
            if !path.exists() {
                "no such file".to_string()
            } else {
                format!("not a loadable library ({err})")
            }
        }
        LibraryError::GetSymbolError { .. } => {
            "not a tessera plugin (the library exports no abi_stable root module)".to_string()
        }
        LibraryError::IncompatibleVersionNumber {
            expected_version,
            actual_version,
            ..
        } => format!(
            "built against tessera-sdk {actual_version}, this host needs a plugin built against \
             tessera-sdk {expected_version} (semver-compatible)"
        ),
        LibraryError::AbiInstability(e) => match package_versions(&e.to_string()) {
            // abi_stable compares the package version of every type: the sdk differs.
            Some((expected, found)) => format!(
                "built against tessera-sdk {found}, this host needs a plugin built against \
                 tessera-sdk {expected} (semver-compatible)"
            ),
            None => "its ABI layout differs from this host's tessera-sdk; rebuild the plugin \
                     against the same tessera-sdk"
                .to_string(),
        },
        LibraryError::InvalidAbiHeader(_) => {
            "its ABI layout differs from this host's tessera-sdk; rebuild the plugin against \
             the same tessera-sdk"
                .to_string()
        }
        LibraryError::RootModule { err, .. } => {
            format!(
                "root module failed to initialise: {}",
                first_line(&err.to_string())
            )
        }
        other => first_line(&other.to_string()),
    }
}

/// (expected, found) from abi_stable's "incompatible package versions Expected: A Found: B"
/// report, if that is the cause.
fn package_versions(report: &str) -> Option<(String, String)> {
    let rest = &report[report.find("incompatible package versions")?..];
    let mut words = rest.split_whitespace();
    words.find(|w| *w == "Expected:")?;
    let expected = words.next()?.to_string();
    words.find(|w| *w == "Found:")?;
    let found = words.next()?.to_string();
    Some((expected, found))
}

fn first_line(s: &str) -> String {
    s.lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("unknown error")
        .to_string()
}

/// The examples the library at `path` exports under [`EXAMPLES_SYMBOL`], after checking their
/// layout against this host's; none if it exports no such symbol (a plugin older than the
/// symbol). A separate symbol rather than a field of the root module: appending to
/// `StageModule` would make abi_stable refuse every plugin built against sdk 0.1.1 ("too many
/// fields", docs/abi-versioning.md), and `Manifest` is not a prefix type.
fn read_examples(path: &Path) -> Result<Vec<PluginExample>, String> {
    use abi_stable::library::RawLibrary;
    use abi_stable::StableAbi;
    // Loaded already by `lib_header_from_path` (this only takes another reference); leaked
    // like every plugin library, which is never unloaded.
    let lib: &'static RawLibrary = Box::leak(Box::new(
        RawLibrary::load_at(path).map_err(|e| first_line(&e.to_string()))?,
    ));
    let symbol = format!("{EXAMPLES_SYMBOL}\0");
    // SAFETY: the symbol's address is that of the `ExamplesExport` static of tessera-sdk's
    // export macro (the name is versioned with the type, see `EXAMPLES_SYMBOL`); the library is
    // never unloaded, so the reference stays valid.
    let export: &'static ExamplesExport =
        match unsafe { lib.get::<*const ExamplesExport>(symbol.as_bytes()) } {
            Ok(s) => unsafe { &**s },
            Err(_) => return Ok(Vec::new()),
        };
    abi_stable::abi_stability::abi_checking::check_layout_compatibility(
        <abi_stable::std_types::RVec<PluginExample> as StableAbi>::LAYOUT,
        export.layout,
    )
    .map_err(|_| "its examples' ABI layout differs from this host's tessera-sdk".to_string())?;
    Ok((export.examples)().into())
}

/// Loads the plugin library at `path` and checks its ABI version and manifest.
pub fn load(path: &Path) -> Result<Plugin, LoadError> {
    let fail = |message: String| LoadError {
        path: path.display().to_string(),
        message,
    };
    if !path.exists() {
        return Err(fail("no such file".into()));
    }
    if path.is_dir() {
        return Err(fail("is a directory, not a plugin library".into()));
    }
    let header = lib_header_from_path(path).map_err(|e| fail(library_error(path, &e)))?;
    let sdk_version = header.version_strings().version.to_string();
    let module = match header.init_root_module::<StageModule_Ref>() {
        Ok(m) => m,
        // abi_stable refuses a plugin whose prefix types have fewer fields than this host's
        // (it was built against an older sdk). If it matches the 0.1.0 layout exactly, read it
        // through the current type: its own prefix metadata makes the appended fields `None`.
        // (Since sdk 0.2.0 changed `CameraInfo` no 0.1.x plugin passes this check either, so
        // it reports the version error; the fallback is kept for the next appending release,
        // docs/abi-versioning.md.)
        Err(e @ LibraryError::AbiInstability(_)) => {
            header
                .init_root_module::<tessera_sdk::abi_v0::StageModule_Ref>()
                .map_err(|_| fail(library_error(path, &e)))?;
            // SAFETY: the library's root module has the 0.1.0 layout, a prefix of the current
            // one; every access to a field after that prefix goes through an accessor that
            // checks the library's own field count.
            unsafe { header.unchecked_layout::<StageModule_Ref>() }
                .map_err(|e| fail(format!("root module failed to initialise: {e}")))?
        }
        Err(e) => return Err(fail(library_error(path, &e))),
    };
    let abi = module.abi_version();
    if abi != ABI_VERSION {
        return Err(fail(format!(
            "plugin ABI version {abi}, this host speaks ABI version {ABI_VERSION}"
        )));
    }
    let manifest = (module.manifest())();
    if manifest.abi_version == 0 && manifest.name.is_empty() {
        return Err(fail(format!("{}", manifest.doc)));
    }
    if manifest.abi_version != ABI_VERSION {
        return Err(fail(format!(
            "manifest ABI version {}, this host speaks ABI version {ABI_VERSION}",
            manifest.abi_version
        )));
    }
    // Fields appended after the prefix read as `None` from a plugin built before them.
    let ranges: Vec<ParamRange> = module.param_ranges().map_or_else(Vec::new, |f| f().into());
    let aovs: Vec<AovSpec> = module.aovs().map_or_else(Vec::new, |f| f().into());
    check_declarations(&manifest, &ranges, &aovs).map_err(fail)?;
    let examples = read_examples(path).map_err(fail)?;
    Ok(Plugin {
        path: path.to_path_buf(),
        module,
        manifest,
        ranges,
        aovs,
        examples,
        sdk_version,
    })
}

/// Directories searched for plugins, in priority order: `--plugin-dir`s, `TESSERA_PLUGIN_PATH`
/// entries, the executable's `deps/` (where cargo rebuilds the cdylibs of the host's
/// dependencies together with the host, so they always match it) and the executable's
/// directory (an installed layout, or copies from an explicit `cargo build -p`).
pub fn search_dirs(plugin_dirs: &[PathBuf]) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = plugin_dirs.to_vec();
    if let Some(paths) = std::env::var_os("TESSERA_PLUGIN_PATH") {
        dirs.extend(std::env::split_paths(&paths).filter(|p| !p.as_os_str().is_empty()));
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(dir) = exe.parent() {
            dirs.push(dir.join("deps"));
            dirs.push(dir.to_path_buf());
        }
    }
    dirs
}

/// Candidate library files in `dir`. Hashed file names (cargo's `lib<name>-<hash>.so` of
/// proc-macros and test harnesses) are skipped: plugin cdylibs are never hashed.
pub fn libraries_in(dir: &Path) -> Vec<PathBuf> {
    let (prefix, suffix) = (std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut libs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(prefix) && n.ends_with(suffix) && !n.contains('-'))
        })
        .collect();
    libs.sort();
    libs
}

/// The plugin registry: every plugin found in the search directories.
pub struct Registry {
    dirs: Vec<PathBuf>,
    /// How many of `dirs` are the user's (`--plugin-dir`, `TESSERA_PLUGIN_PATH`); the rest
    /// are the executable's, where the shipped plugins are.
    user_dirs: usize,
}

/// Whether two paths are one file (the same inode: cargo hard-links a cdylib from `deps/`).
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (std::fs::metadata(a), std::fs::metadata(b)) {
            (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        std::fs::canonicalize(a).ok() == std::fs::canonicalize(b).ok()
    }
}

impl Registry {
    /// A registry over [`search_dirs`].
    pub fn new(plugin_dirs: &[PathBuf]) -> Self {
        let dirs = search_dirs(plugin_dirs);
        let exe_dirs = usize::from(std::env::current_exe().is_ok_and(|e| e.parent().is_some()));
        Registry {
            user_dirs: dirs.len() - 2 * exe_dirs,
            dirs,
        }
    }

    /// One warning per plugin in a user's directory (`--plugin-dir`, `TESSERA_PLUGIN_PATH`)
    /// that shadows a shipped plugin of the same name (found first, it is the one a name or a
    /// preset loads): both paths named. Empty when there is no user directory.
    pub fn shadowing(&self) -> Vec<String> {
        let (user, shipped) = self.dirs.split_at(self.user_dirs);
        if user.is_empty() {
            return Vec::new();
        }
        let load_all = |dirs: &[PathBuf]| -> Vec<Plugin> {
            dirs.iter()
                .flat_map(|d| libraries_in(d))
                .filter_map(|lib| load(&lib).ok())
                .collect()
        };
        let shipped = load_all(shipped);
        let mut warnings = Vec::new();
        for p in load_all(user) {
            let Some(s) = shipped
                .iter()
                .find(|s| s.manifest.name == p.manifest.name && !same_file(&s.path, &p.path))
            else {
                continue;
            };
            let line = format!(
                "plugin `{}` in {} shadows the shipped one in {}",
                p.manifest.name,
                p.path.display(),
                s.path.display()
            );
            if !warnings.contains(&line) {
                warnings.push(line);
            }
        }
        warnings
    }

    /// Every discovered plugin (first occurrence of each name wins) and the libraries that
    /// failed to load (path, error).
    pub fn discover(&self) -> (Vec<Plugin>, Vec<LoadError>) {
        let mut found: Vec<Plugin> = Vec::new();
        let mut failed = Vec::new();
        for dir in &self.dirs {
            for lib in libraries_in(dir) {
                match load(&lib) {
                    Ok(p) if !found.iter().any(|f| f.manifest.name == p.manifest.name) => {
                        found.push(p)
                    }
                    Ok(_) => {}
                    Err(e) => failed.push(e),
                }
            }
        }
        (found, failed)
    }

    /// Resolves a `--raygen/--trace/--shade` argument: a path (contains a path separator or
    /// exists as a file) or a plugin name looked up in the search directories.
    pub fn resolve(&self, spec: &str, slot: StageKind) -> Result<Plugin, LoadError> {
        let as_path = Path::new(spec);
        if spec.contains(std::path::MAIN_SEPARATOR) || spec.contains('/') || as_path.is_file() {
            return load(as_path);
        }
        // Fast path: the file named after the plugin (my-shade -> libmy_shade.so).
        let file = format!(
            "{}{}{}",
            std::env::consts::DLL_PREFIX,
            spec.replace('-', "_"),
            std::env::consts::DLL_SUFFIX
        );
        // A library of that file name that does not load is the likely one meant: its own
        // error (another ABI version or layout, no root module) says why, not "found neither".
        let mut broken: Option<LoadError> = None;
        for dir in &self.dirs {
            let candidate = dir.join(&file);
            if candidate.is_file() {
                match load(&candidate) {
                    Ok(p) if p.manifest.name.as_str() == spec => return Ok(p),
                    Ok(_) => {}
                    Err(e) => {
                        broken.get_or_insert(e);
                    }
                }
            }
        }
        let (found, _) = self.discover();
        if let Some(p) = found.iter().find(|p| p.manifest.name.as_str() == spec) {
            return Ok(p.clone());
        }
        if let Some(e) = broken {
            return Err(LoadError {
                path: e.path,
                message: format!(
                    "the library of plugin `{spec}` does not load: {}",
                    e.message
                ),
            });
        }
        let names: Vec<String> = found
            .iter()
            .filter(|p| p.manifest.stage == slot)
            .map(|p| p.manifest.name.to_string())
            .collect();
        // The argument was neither: say both, so `--shade libfoo.so` run from the wrong
        // directory is not mistaken for a misspelt plugin name.
        let cwd = std::env::current_dir()
            .map(|d| d.display().to_string())
            .unwrap_or_else(|_| ".".to_string());
        Err(LoadError {
            path: spec.to_string(),
            message: format!(
                "looked for a file and a plugin name, found neither: no such file in {cwd}, and \
                 no {} plugin of that name (available: {}; searched {}; add --plugin-dir DIR \
                 for plugins elsewhere)",
                slot.cli_name(),
                if names.is_empty() {
                    "none".to_string()
                } else {
                    names.join(", ")
                },
                self.dirs
                    .iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::prelude::{AovMeaning, ManifestBuilder, PluginManifest};

    fn declared() -> PluginManifest {
        ManifestBuilder::new("p", "0", StageKind::Shade)
            .param_in("r", Value::Float(0.5), 0.0, 1.0, "a radius")
            .param_in("n", Value::Int(3), 1.0, 8.0, "a count")
            .param("flag", Value::Bool(true), "a flag")
            .aov("p.depth", 1, AovMeaning::DATA, "depth")
            .aov("p.normal", 3, AovMeaning::DATA, "normal")
            .aov_channels(&["X", "Y", "Z"])
            .build()
    }

    fn check(m: &PluginManifest) -> Result<(), String> {
        check_declarations(&m.manifest, &m.ranges, &m.aovs)
    }

    #[test]
    fn sound_declarations_pass() {
        assert_eq!(check(&declared()), Ok(()));
    }

    #[test]
    fn each_broken_declaration_is_refused_naming_it() {
        type Break = fn(&mut PluginManifest);
        let cases: [(Break, &str); 7] = [
            (
                |m| m.ranges[0].name = "nope".into(),
                "unknown parameter `nope`",
            ),
            (
                |m| m.ranges[0].name = "flag".into(),
                "non-numeric parameter `flag`",
            ),
            (
                |m| m.ranges[1].min = 4.0,
                "default 3 is not inside its range [4, 8]",
            ),
            (|m| m.ranges[0].max = f64::NAN, "parameter `r`"),
            (|m| m.aovs[0].channels = 5, "`p.depth` has 5 channels"),
            (
                |m| m.aovs[1].channel_names.truncate(2),
                "names 2 channels but has 3",
            ),
            (
                |m| m.aovs[1].name = "p.depth".into(),
                "`p.depth` is declared twice",
            ),
        ];
        for (broken, needle) in cases {
            let mut m = declared();
            broken(&mut m);
            let e = check(&m).expect_err(needle);
            assert!(e.contains(needle), "`{e}` lacks `{needle}`");
        }
        let mut m = declared();
        m.aovs[0].name = "p depth".into();
        assert!(check(&m).unwrap_err().contains("invalid name"));
    }
}
