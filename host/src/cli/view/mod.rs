//! Provides `tessera view`: a live progressive viewer. A native window (winit + softbuffer: a
//! plain pixel buffer, no GPU or system library needed, and the framebuffer is shown exactly as
//! rendered) shows the image converging while the chain renders on the tile pool in a background
//! thread ([`session`]). Mouse and keys move the camera, which restarts the render (a new
//! epoch, as `--camera-change-at` does), switch what is shown, change parameters or the chain,
//! flip or split between two chains (A/B), and save what is shown.
//!
//! Controls: left drag orbit, right or middle drag pan, wheel zoom; arrows orbit, `+`/`-` zoom;
//! `b` cycles A, B and the A|B split; `i` image, `h` heatmap, `m` active mask, `d` difference
//! x100; `c` next chain on A; `e`/`E` halve/double A's `epsilon`, `n`/`N` lower/raise its
//! `n_eps`; `s` saves EXR, PNG and stats of both sides; `q` or Esc quits.
//!
//! Test hook: `TESSERA_VIEW_SCRIPT` holds `;`-separated steps the window carries out as if a
//! user did: `until:N` (render to N frames per epoch, then wait), `orbit:DX,DY` (a left drag of
//! DX, DY pixels), `key:K`, `shot:FILE.png` (the window's pixels, with a `FILE.png.json` of the
//! HUD and both sides' counters), `quit`.

pub mod hud;
pub mod orbit;
pub mod session;

use std::num::NonZeroU32;
use std::path::PathBuf;
use std::rc::Rc;
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use winit::application::ApplicationHandler;
use winit::dpi::{PhysicalPosition, PhysicalSize};
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use super::render::preset_with;
use super::{parse_resolution, parse_set, CliError, PluginDirs};
use crate::chain::{check_repeats, JobOptions};
use crate::engine::Engine;
use crate::scene::CameraDesc;
use session::{Command, Display, Published, Session, Status};

/// Arguments of `tessera view`.
#[derive(clap::Args, Debug)]
pub struct ViewArgs {
    /// Scene: `default`, a TOML scene file, or a mesh file.
    #[arg(default_value = "default")]
    pub scene: String,
    /// Define a parameter of a Mitsuba scene (.xml): `$NAME` in the file reads VALUE,
    /// overriding its `<default>` (Mitsuba's own `-D`; repeatable).
    #[arg(short = 'D', value_name = "NAME=VALUE", value_parser = crate::cli::parse_set)]
    pub define: Vec<(String, String)>,
    /// Side A's chain: a preset (stock, adaptive, variance), RAYGEN/TRACE/SHADE plugin names,
    /// raygen=LIB,trace=LIB,shade=LIB, or a chain file FILE.toml.
    #[arg(long, value_name = "CHAIN", default_value = "stock")]
    pub chain: String,
    /// Replace A's RayGeneration (library path or plugin name).
    #[arg(long, value_name = "LIB")]
    pub raygen: Option<String>,
    /// Replace A's Trace.
    #[arg(long, value_name = "LIB")]
    pub trace: Option<String>,
    /// Replace A's Shade.
    #[arg(long, value_name = "LIB")]
    pub shade: Option<String>,
    /// Side B's chain, in `--chain`'s syntax (`b` flips or splits between A and B); `none` for
    /// no side B.
    #[arg(long = "ab", value_name = "CHAIN|none", default_value = "adaptive")]
    pub ab: String,
    /// A stage parameter of side A's chain or an engine setting (both sides), as for `render`.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
    pub set: Vec<(String, String)>,
    /// A stage parameter of side B's chain.
    #[arg(long = "set-b", value_name = "KEY=VALUE", value_parser = parse_set)]
    pub set_b: Vec<(String, String)>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<u32>,
    /// Image size (default: the scene's).
    #[arg(long, value_name = "WxH", value_parser = parse_resolution)]
    pub resolution: Option<(u32, u32)>,
    /// Seed of every random number (as for `render`).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    /// Directory the `s` key saves into.
    #[arg(long, value_name = "DIR", default_value = ".")]
    pub save_dir: PathBuf,
    /// Where else to look for plugins.
    #[command(flatten)]
    pub dirs: PluginDirs,
}

/// The one-line reason there is no display, if there is none.
fn no_display() -> Option<String> {
    let set = |v: &str| std::env::var_os(v).is_some_and(|s| !s.is_empty());
    (!set("DISPLAY") && !set("WAYLAND_DISPLAY")).then(|| {
        "tessera view: no display (DISPLAY and WAYLAND_DISPLAY are unset); run it on a desktop \
         or under xvfb-run, or use `tessera render`"
            .to_string()
    })
}

/// Runs `tessera view`.
pub fn run(args: ViewArgs) -> Result<(), CliError> {
    if let Some(why) = no_display() {
        return Err(CliError::input(why));
    }
    check_repeats(&args.set).map_err(CliError::input)?;
    check_repeats(&args.set_b).map_err(CliError::input)?;
    let spec = preset_with(&args.chain, [&args.raygen, &args.trace, &args.shade])?;
    let options = JobOptions {
        resolution: args.resolution,
        seed: args.seed,
        threads: args.threads.map(|t| t as usize),
        plugin_dirs: args.dirs.plugin_dir.clone(),
        defines: args.define.clone(),
    };
    // The chains are built by the session (A now, B and every switch later).
    let job = super::prepare_job(&args.scene, &args.set, None, &options, false)?;
    let (width, height) = job.size;
    let threads = job.threads;
    let a = (spec, job.sets.clone());
    let b = match args.ab.as_str() {
        "none" => None,
        name => Some((
            preset_with(name, [&None, &None, &None])?,
            args.set_b.clone(),
        )),
    };
    if !args.save_dir.is_dir() {
        return Err(CliError::input(format!(
            "--save-dir {}: not a directory",
            args.save_dir.display()
        )));
    }
    let script = match std::env::var("TESSERA_VIEW_SCRIPT") {
        Ok(s) => Script::parse(&s).map_err(CliError::input)?,
        Err(_) => Script::default(),
    };
    let camera = job.scene.camera;
    let engine = Engine::new(job.scene, job.settings);
    let session = Session::new(
        engine,
        job.registry,
        job.scene_sets,
        threads,
        (width, height),
        a,
        b,
    )
    .map_err(CliError::input)?;
    let event_loop = EventLoop::new()
        .map_err(|e| CliError::input(format!("tessera view: cannot open the display: {e}")))?;
    let published = Arc::new(Mutex::new(Published::default()));
    let (tx, rx) = std::sync::mpsc::channel();
    let out = Arc::clone(&published);
    let worker = std::thread::Builder::new()
        .name("tessera-view-render".into())
        .spawn(move || session.run(rx, out))
        .map_err(CliError::runtime)?;
    let mut app = App {
        size: (width, height),
        window: None,
        surface: None,
        published,
        tx,
        camera,
        view: View::A,
        display: Display::Image,
        drag: None,
        cursor: PhysicalPosition::new(0.0, 0.0),
        save_dir: args.save_dir.clone(),
        script,
        shown: Vec::new(),
        hud: Vec::new(),
        status: (Status::default(), None),
        acked: 0,
        error: None,
    };
    event_loop.set_control_flow(ControlFlow::WaitUntil(Instant::now()));
    let result = event_loop.run_app(&mut app);
    let _ = app.tx.send(Command::Quit);
    let _ = worker.join();
    result.map_err(|e| CliError::runtime(format!("tessera view: {e}")))?;
    match app.error {
        Some(e) => Err(CliError::runtime(e)),
        None => Ok(()),
    }
}

/// Which side the window shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum View {
    A,
    B,
    Split,
}

/// The test hook's steps.
#[derive(Debug, Default)]
struct Script {
    steps: std::collections::VecDeque<Step>,
    /// The frame count the current `until` step waits for, and that step's number.
    waiting: Option<(u32, u64)>,
    /// Steps numbered so far.
    count: u64,
    /// A `shot` waits for the next redraw.
    shot: Option<PathBuf>,
}

#[derive(Debug, Clone, PartialEq)]
enum Step {
    Until(u32),
    Orbit(f64, f64),
    Key(String),
    Shot(PathBuf),
    Quit,
}

impl Script {
    fn parse(text: &str) -> Result<Script, String> {
        let bad = |s: &str| format!("TESSERA_VIEW_SCRIPT: cannot read step `{s}`");
        let mut steps = std::collections::VecDeque::new();
        for s in text.split(';').map(str::trim).filter(|s| !s.is_empty()) {
            let (k, v) = s.split_once(':').unwrap_or((s, ""));
            steps.push_back(match k {
                "until" => Step::Until(v.parse().map_err(|_| bad(s))?),
                "orbit" => {
                    let (x, y) = v.split_once(',').ok_or_else(|| bad(s))?;
                    Step::Orbit(
                        x.parse().map_err(|_| bad(s))?,
                        y.parse().map_err(|_| bad(s))?,
                    )
                }
                "key" if !v.is_empty() => Step::Key(v.to_string()),
                "shot" if !v.is_empty() => Step::Shot(PathBuf::from(v)),
                "quit" => Step::Quit,
                _ => return Err(bad(s)),
            });
        }
        Ok(Script {
            steps,
            ..Script::default()
        })
    }
}

struct App {
    size: (u32, u32),
    window: Option<Rc<Window>>,
    surface: Option<softbuffer::Surface<Rc<Window>, Rc<Window>>>,
    published: Arc<Mutex<Published>>,
    tx: Sender<Command>,
    camera: CameraDesc,
    view: View,
    display: Display,
    drag: Option<MouseButton>,
    cursor: PhysicalPosition<f64>,
    save_dir: PathBuf,
    script: Script,
    shown: Vec<u32>,
    hud: Vec<String>,
    status: (Status, Option<Status>),
    acked: u64,
    error: Option<String>,
}

impl App {
    fn send(&self, c: Command) {
        let _ = self.tx.send(c);
    }

    fn move_camera(&mut self, c: CameraDesc) {
        self.camera = c;
        self.send(Command::Camera(c));
    }

    /// A drag of (dx, dy) pixels with `button`.
    fn drag_by(&mut self, button: MouseButton, dx: f64, dy: f64) {
        let h = f64::from(self.size.1.max(1));
        let c = match button {
            MouseButton::Left => orbit::orbit(&self.camera, (-dx * 0.4) as f32, (-dy * 0.4) as f32),
            _ => orbit::pan(&self.camera, (dx / h) as f32, (dy / h) as f32),
        };
        self.move_camera(c);
    }

    fn key(&mut self, key: &str, el: &ActiveEventLoop) {
        let status = self.status.0.clone();
        let param = |name: &str| -> Option<f64> {
            status
                .params
                .split(' ')
                .find_map(|p| p.strip_prefix(&format!("{name}=")))
                .and_then(|v| v.parse().ok())
        };
        match key {
            "q" | "Escape" => el.exit(),
            "b" => {
                let has_b = self.status.1.is_some();
                self.view = match (self.view, has_b) {
                    (_, false) => View::A,
                    (View::A, true) => View::B,
                    (View::B, true) => View::Split,
                    (View::Split, true) => View::A,
                };
            }
            "i" | "h" | "m" | "d" => {
                self.display = match key {
                    "h" => Display::Heatmap,
                    "m" => Display::Mask,
                    "d" => Display::Diff,
                    _ => Display::Image,
                };
                self.send(Command::Display(self.display));
            }
            "c" => self.send(Command::NextChain),
            "e" | "E" => {
                if let Some(eps) = param("epsilon") {
                    let v = if key == "e" { eps * 0.5 } else { eps * 2.0 };
                    self.send(Command::Set("epsilon".into(), v.to_string()));
                }
            }
            "n" | "N" => {
                if let Some(n) = param("n_eps") {
                    let v = if key == "n" {
                        (n - 5.0).max(0.0)
                    } else {
                        n + 5.0
                    };
                    self.send(Command::Set("n_eps".into(), v.to_string()));
                }
            }
            "s" => self.send(Command::Save(self.save_dir.clone())),
            "+" | "=" => self.move_camera(orbit::zoom(&self.camera, 0.9)),
            "-" => self.move_camera(orbit::zoom(&self.camera, 1.1)),
            "ArrowLeft" => self.move_camera(orbit::orbit(&self.camera, -5.0, 0.0)),
            "ArrowRight" => self.move_camera(orbit::orbit(&self.camera, 5.0, 0.0)),
            "ArrowUp" => self.move_camera(orbit::orbit(&self.camera, 0.0, 5.0)),
            "ArrowDown" => self.move_camera(orbit::orbit(&self.camera, 0.0, -5.0)),
            _ => {}
        }
    }

    /// The HUD lines for the current state.
    fn hud_lines(&self) -> Vec<String> {
        let line = |tag: &str, s: &Status| {
            format!(
                "{tag} frame {} epoch {} spp {:.1} active {:.1}% {:.2} Mrays/s{}",
                s.frames,
                s.epoch,
                s.spp,
                s.active * 100.0,
                s.mrays,
                if s.converged { " CONVERGED" } else { "" }
            )
        };
        let mut lines = Vec::new();
        let (a, b) = (&self.status.0, &self.status.1);
        if self.view != View::B {
            lines.push(line("A", a));
            lines.push(format!("  {} {}", a.chain, a.params));
        }
        if let (Some(b), true) = (b, self.view != View::A) {
            lines.push(line("B", b));
            lines.push(format!("  {} {}", b.chain, b.params));
        }
        lines.push(format!(
            "{:?} {:?} | drag: orbit/pan, wheel: zoom, b: A/B, i h m d, c, e/E, n/N, s: save",
            self.view, self.display
        ));
        lines
    }

    /// Composes the window's pixels from the published images.
    fn compose(&mut self) {
        let (w, h) = (self.size.0 as usize, self.size.1 as usize);
        let p = self.published.lock().unwrap_or_else(|e| e.into_inner());
        // Status and acknowledgement from one publication, so a wait never sees counters from
        // before the command it waits for.
        self.status = (p.a.status.clone(), p.b.as_ref().map(|b| b.status.clone()));
        self.acked = p.acked;
        if let Some(e) = &p.error {
            self.hud = vec![format!("error: {e}")];
        }
        let a = &p.a.pixels;
        let b = p.b.as_ref().map(|b| &b.pixels).unwrap_or(a);
        let mut px = vec![0u32; w * h];
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let src = match self.view {
                    View::A => a,
                    View::B => b,
                    View::Split if x < w / 2 => a,
                    View::Split => b,
                };
                px[i] = src.get(i).copied().unwrap_or(0);
            }
        }
        let error = p.error.clone();
        drop(p);
        if self.view == View::Split {
            for y in 0..h {
                px[y * w + w / 2] = 0x00ff_ff00;
            }
        }
        let mut lines = self.hud_lines();
        if let Some(e) = error {
            lines.push(format!("error: {e}"));
        }
        let mut canvas = hud::Canvas {
            pixels: &mut px,
            width: w,
            height: h,
        };
        canvas.hud(&lines);
        self.hud = lines;
        self.shown = px;
    }

    fn redraw(&mut self) {
        self.compose();
        let (Some(window), Some(surface)) = (&self.window, &mut self.surface) else {
            return;
        };
        let size = window.inner_size();
        let (Some(sw), Some(sh)) = (NonZeroU32::new(size.width), NonZeroU32::new(size.height))
        else {
            return;
        };
        if surface.resize(sw, sh).is_err() {
            return;
        }
        if let Ok(mut buf) = surface.buffer_mut() {
            let (w, h) = (self.size.0 as usize, self.size.1 as usize);
            let (bw, bh) = (size.width as usize, size.height as usize);
            for y in 0..bh {
                for x in 0..bw {
                    // Nearest pixel when the window is not the image's size.
                    let (sx, sy) = (x * w / bw.max(1), y * h / bh.max(1));
                    buf[y * bw + x] = self.shown[sy * w + sx];
                }
            }
            let _ = buf.present();
        }
        if let Some(path) = self.script.shot.take() {
            if let Err(e) = self.write_shot(&path) {
                self.error = Some(e);
            }
        }
    }

    fn write_shot(&self, path: &std::path::Path) -> Result<(), String> {
        let (w, h) = self.size;
        // The inverse of the sRGB encoding, so the PNG writer gives back the shown bytes.
        let lin = |c: u32| {
            let v = c as f32 / 255.0;
            if v <= 0.04045 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        };
        let px = self
            .shown
            .iter()
            .map(|&p| [lin(p >> 16 & 255), lin(p >> 8 & 255), lin(p & 255)]);
        crate::film::output::write_png_rgb(path, w, h, px).map_err(|e| e.to_string())?;
        let status = |s: &Status| {
            serde_json::json!({
                "frames": s.frames, "epoch": s.epoch, "spp": s.spp, "active": s.active,
                "converged": s.converged, "chain": s.chain, "params": s.params,
            })
        };
        let info = serde_json::json!({
            "hud": self.hud,
            "view": format!("{:?}", self.view),
            "a": status(&self.status.0),
            "b": self.status.1.as_ref().map(status),
            "pixels": self.shown,
        });
        let json_path = PathBuf::from(format!("{}.json", path.display()));
        crate::film::output::write_text(&json_path, &info.to_string()).map_err(|e| e.to_string())
    }

    /// Carries out the script's next steps that can run now.
    fn script_tick(&mut self, el: &ActiveEventLoop) {
        if self.script.shot.is_some() {
            return;
        }
        if let Some((n, seq)) = self.script.waiting {
            self.compose();
            let acked = self.acked;
            let done = |s: &Status| s.frames >= n || s.converged;
            if acked < seq || !(done(&self.status.0) && self.status.1.as_ref().is_none_or(done)) {
                return;
            }
            self.script.waiting = None;
        }
        while let Some(step) = self.script.steps.pop_front() {
            match step {
                Step::Until(n) => {
                    self.script.count += 1;
                    self.send(Command::Until(Some(n), self.script.count));
                    self.script.waiting = Some((n, self.script.count));
                    return;
                }
                Step::Orbit(dx, dy) => self.drag_by(MouseButton::Left, dx, dy),
                Step::Key(k) => self.key(&k, el),
                Step::Shot(p) => {
                    self.script.shot = Some(p);
                    return;
                }
                Step::Quit => {
                    el.exit();
                    return;
                }
            }
        }
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.window.is_some() {
            return;
        }
        let attrs = Window::default_attributes()
            .with_title("tessera view")
            .with_inner_size(PhysicalSize::new(self.size.0, self.size.1));
        let window = match el.create_window(attrs) {
            Ok(w) => Rc::new(w),
            Err(e) => {
                self.error = Some(format!("tessera view: cannot open a window: {e}"));
                el.exit();
                return;
            }
        };
        let surface = softbuffer::Context::new(Rc::clone(&window))
            .and_then(|c| softbuffer::Surface::new(&c, Rc::clone(&window)));
        match surface {
            Ok(s) => self.surface = Some(s),
            Err(e) => {
                self.error = Some(format!("tessera view: cannot draw into the window: {e}"));
                el.exit();
                return;
            }
        }
        self.window = Some(window);
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        match event {
            WindowEvent::CloseRequested => el.exit(),
            WindowEvent::RedrawRequested => self.redraw(),
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed => {
                let name = match &event.logical_key {
                    Key::Character(s) => s.to_string(),
                    Key::Named(NamedKey::Escape) => "Escape".into(),
                    Key::Named(NamedKey::ArrowLeft) => "ArrowLeft".into(),
                    Key::Named(NamedKey::ArrowRight) => "ArrowRight".into(),
                    Key::Named(NamedKey::ArrowUp) => "ArrowUp".into(),
                    Key::Named(NamedKey::ArrowDown) => "ArrowDown".into(),
                    _ => String::new(),
                };
                self.key(&name, el);
            }
            WindowEvent::MouseInput { state, button, .. } => {
                self.drag = (state == ElementState::Pressed).then_some(button);
            }
            WindowEvent::CursorMoved { position, .. } => {
                let (dx, dy) = (position.x - self.cursor.x, position.y - self.cursor.y);
                self.cursor = position;
                if let Some(b) = self.drag {
                    if dx != 0.0 || dy != 0.0 {
                        self.drag_by(b, dx, dy);
                    }
                }
            }
            WindowEvent::MouseWheel { delta, .. } => {
                let lines = match delta {
                    MouseScrollDelta::LineDelta(_, y) => f64::from(y),
                    MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                };
                if lines != 0.0 {
                    let c = orbit::zoom(&self.camera, 0.9f32.powf(lines as f32));
                    self.move_camera(c);
                }
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, el: &ActiveEventLoop) {
        self.script_tick(el);
        if let Some(w) = &self.window {
            w.request_redraw();
        }
        // About 60 redraws a second; rendering never waits for them.
        el.set_control_flow(ControlFlow::WaitUntil(
            Instant::now() + Duration::from_millis(16),
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn script_steps_parse_and_bad_ones_are_named() {
        let s = Script::parse("until:5; orbit:30,-4 ;key:b;shot:a.png;quit").unwrap();
        assert_eq!(
            s.steps.into_iter().collect::<Vec<_>>(),
            [
                Step::Until(5),
                Step::Orbit(30.0, -4.0),
                Step::Key("b".into()),
                Step::Shot("a.png".into()),
                Step::Quit
            ]
        );
        let e = Script::parse("until:x").unwrap_err();
        assert!(e.contains("`until:x`"), "{e}");
        assert!(Script::parse("fly:1").is_err());
    }
}
