//! Provides the AOVs of a chain: finding the ones a user asks for among what the three stages
//! declare (before any work), and having the stages fill them after the last frame.
//!
//! The host knows an AOV only by its declaration ([`tessera_sdk::abi::AovSpec`]: name,
//! channels, meaning); the stage that declared it fills it tile by tile through
//! `Stage::fill_aov` (docs/architecture.md, "Outputs").

use abi_stable::std_types::RSliceMut;
use tessera_sdk::abi::{AovMeaning, FrameContext, StageKind, TILE_SIZE};

use super::{with_scratch_tile, Chain, StageSlot};
use crate::film::aov::{default_channel_names, AovImage};

/// One AOV to collect: which stage slot declares it and its index there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AovRequest {
    /// The stage slot.
    pub slot: StageKind,
    /// Index into that plugin's declared AOVs.
    pub index: u32,
}

impl Chain {
    /// The slots in chain order with their kinds.
    pub fn slots(&self) -> [(&StageSlot, StageKind); 3] {
        [
            (&self.raygen, StageKind::RayGeneration),
            (&self.trace, StageKind::Trace),
            (&self.shade, StageKind::Shade),
        ]
    }

    fn slot(&self, kind: StageKind) -> &StageSlot {
        match kind {
            StageKind::RayGeneration => &self.raygen,
            StageKind::Trace => &self.trace,
            StageKind::Shade => &self.shade,
        }
    }

    /// Every AOV the chain declares, in chain order.
    pub fn declared_aovs(&self) -> Vec<(AovRequest, &tessera_sdk::abi::AovSpec)> {
        self.slots()
            .into_iter()
            .flat_map(|(s, slot)| {
                s.plugin.aovs.iter().enumerate().map(move |(i, a)| {
                    (
                        AovRequest {
                            slot,
                            index: i as u32,
                        },
                        a,
                    )
                })
            })
            .collect()
    }

    /// The first declared AOV with `meaning`.
    pub fn aov_with_meaning(&self, meaning: AovMeaning) -> Option<AovRequest> {
        self.declared_aovs()
            .into_iter()
            .find(|(_, a)| a.meaning == meaning)
            .map(|(r, _)| r)
    }

    /// The requests for `names` (`all` selects every declared AOV); an unknown name is an error
    /// naming it and the declared ones.
    pub fn resolve_aovs(&self, names: &[String]) -> Result<Vec<AovRequest>, String> {
        let declared = self.declared_aovs();
        let mut out: Vec<AovRequest> = Vec::new();
        for name in names {
            let found: Vec<AovRequest> = if name == "all" {
                declared.iter().map(|(r, _)| *r).collect()
            } else {
                match declared.iter().find(|(_, a)| a.name.as_str() == name) {
                    Some((r, _)) => vec![*r],
                    None => {
                        let list: Vec<&str> =
                            declared.iter().map(|(_, a)| a.name.as_str()).collect();
                        return Err(format!(
                            "--aov {name}: no stage of the chain declares it (declared: {})",
                            if list.is_empty() {
                                "none".to_string()
                            } else {
                                list.join(", ")
                            }
                        ));
                    }
                }
            };
            for r in found {
                if !out.contains(&r) {
                    out.push(r);
                }
            }
        }
        Ok(out)
    }

    /// Has the stages fill `requests` for the whole image, after the last frame: `ctx` is that
    /// frame's context. Runs tile by tile on the calling thread.
    pub fn collect_aovs(
        &self,
        ctx: &FrameContext,
        requests: &[AovRequest],
    ) -> Result<Vec<AovImage>, String> {
        let (width, height) = (ctx.info.width, ctx.info.height);
        let mut images = Vec::with_capacity(requests.len());
        for r in requests {
            let slot = self.slot(r.slot);
            let spec = &slot.plugin.aovs[r.index as usize];
            let n = spec.channels as usize;
            let channels = if spec.channel_names.is_empty() {
                default_channel_names(spec.channels)
            } else {
                spec.channel_names.iter().map(|s| s.to_string()).collect()
            };
            let mut data = vec![0.0f32; width as usize * height as usize * n];
            let mut scratch = vec![0.0f32; (TILE_SIZE * TILE_SIZE) as usize * n];
            for index in 0..ctx.info.tiles_x * ctx.info.tiles_y {
                with_scratch_tile(|tile| -> Result<(), String> {
                    tile.index = index;
                    tile.x0 = (index % ctx.info.tiles_x) * TILE_SIZE;
                    tile.y0 = (index / ctx.info.tiles_x) * TILE_SIZE;
                    tile.width = (width - tile.x0).min(TILE_SIZE);
                    tile.height = (height - tile.y0).min(TILE_SIZE);
                    let len = (tile.width * tile.height) as usize * n;
                    let out = &mut scratch[..len];
                    out.fill(0.0);
                    slot.stage
                        .fill_aov(ctx, r.index, tile, RSliceMut::from_mut_slice(out))
                        .into_result()
                        .map_err(|e| {
                            format!(
                                "{} ({}) could not fill AOV `{}` on tile {index}: {e}",
                                slot.name(),
                                r.slot.cli_name(),
                                spec.name
                            )
                        })?;
                    for y in 0..tile.height {
                        let row = (y * tile.width) as usize * n;
                        let at = ((tile.y0 + y) * width + tile.x0) as usize * n;
                        let w = tile.width as usize * n;
                        data[at..at + w].copy_from_slice(&out[row..row + w]);
                    }
                    Ok(())
                })?;
            }
            images.push(AovImage {
                name: spec.name.to_string(),
                plugin: slot.name().to_string(),
                meaning: spec.meaning,
                channels,
                data,
            });
        }
        Ok(images)
    }
}
