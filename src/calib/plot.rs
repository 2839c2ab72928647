//! `calibrate --plot`: per camera the ball detections a calibration used, over the image,
//! each coloured by its reprojection error, and the 4x4 coverage grid.
//!
//! Drawn with plotters into an RGB buffer in the bundled font (see [`crate::plot`]), then
//! encoded as PNG. Colours run from green (0 px) through yellow to red at
//! [`RED_AT_RMS`] times the overall RMS (or more), so a cluster of red points shows where
//! detections disagree with the rig (a blurred ball, a wrong region, a lens not modelled).

use std::path::Path;

use plotters::prelude::*;

use super::PointResidual;
use crate::overlay::image::{rgb_len, write_png};
use crate::plot::{register_font, FAMILY};

/// A point this many times the RMS from its projection (or further) is drawn red.
pub const RED_AT_RMS: f64 = 3.0;

/// Default figure size, px.
pub const DEFAULT_SIZE: (u32, u32) = (1280, 560);

fn residual_color(r: f64, red_at: f64) -> RGBColor {
    let t = (r / red_at.max(1e-9)).clamp(0.0, 1.0);
    // green -> yellow -> red
    let (red, green) = if t < 0.5 {
        (t * 2.0, 1.0)
    } else {
        (1.0, 2.0 - 2.0 * t)
    };
    RGBColor((red * 220.0) as u8, (green * 180.0) as u8, 40)
}

/// Draws the figure into packed RGB of `size`. `image` is the cameras' image size and
/// `rms_px` the overall RMS (the colour scale).
pub fn render(
    points: &[PointResidual],
    image: (u32, u32),
    rms_px: f64,
    title: &str,
    size: (u32, u32),
) -> Result<Vec<u8>, String> {
    register_font();
    let err = |e: &dyn std::fmt::Display| e.to_string();
    let mut rgb = vec![255u8; rgb_len(size.0, size.1)];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let (top, body) = root.split_vertically(36);
        top.draw(&Text::new(
            title.to_string(),
            (12, 8),
            (FAMILY, 18).into_font(),
        ))
        .map_err(|e| err(&e))?;
        let red_at = RED_AT_RMS * rms_px;
        let panels = body.split_evenly((1, 2));
        for (k, panel) in panels.iter().enumerate() {
            let (w, h) = (image.0 as f64, image.1 as f64);
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!(
                        "{} camera: detections by reprojection error (green 0, red >= {red_at:.2} px)",
                        super::CAMERAS[k]
                    ),
                    (FAMILY, 15),
                )
                .margin(10)
                .x_label_area_size(32)
                .y_label_area_size(44)
                .build_cartesian_2d(0f64..w, h..0f64)
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc("u (px)")
                .y_desc("v (px)")
                .x_labels(5)
                .y_labels(5)
                .label_style((FAMILY, 12))
                .bold_line_style(RGBColor(225, 225, 225))
                .light_line_style(TRANSPARENT)
                .draw()
                .map_err(|e| err(&e))?;
            // The 4x4 coverage grid.
            for i in 1..4 {
                let x = w * f64::from(i) / 4.0;
                let y = h * f64::from(i) / 4.0;
                let grid = RGBColor(160, 160, 200).stroke_width(1);
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(x, 0.0), (x, h)],
                        grid,
                    )))
                    .map_err(|e| err(&e))?;
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(0.0, y), (w, y)],
                        grid,
                    )))
                    .map_err(|e| err(&e))?;
            }
            chart
                .draw_series(points.iter().filter(|p| p.camera == k).map(|p| {
                    Circle::new(
                        (p.px.x, p.px.y),
                        2,
                        residual_color(p.residual_px, red_at).filled(),
                    )
                }))
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    Ok(rgb)
}

/// Renders the figure and writes it as a PNG of [`DEFAULT_SIZE`].
pub fn write(
    path: &Path,
    points: &[PointResidual],
    image: (u32, u32),
    rms_px: f64,
    title: &str,
) -> std::io::Result<()> {
    let size = DEFAULT_SIZE;
    let rgb = render(points, image, rms_px, title, size).map_err(std::io::Error::other)?;
    write_png(path, size.0, size.1, &rgb)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    #[test]
    fn draws_points_in_residual_colours() {
        let pts: Vec<PointResidual> = (0..40)
            .map(|i| PointResidual {
                camera: i % 2,
                px: DVec2::new(10.0 + 3.0 * i as f64, 20.0 + 2.0 * i as f64),
                residual_px: if i < 20 { 0.0 } else { 5.0 },
            })
            .collect();
        let rgb = render(&pts, (160, 120), 0.5, "test", (640, 300)).unwrap();
        assert_eq!(rgb.len(), 640 * 300 * 3);
        let has = |c: RGBColor| rgb.chunks(3).any(|p| p == [c.0, c.1, c.2]);
        assert!(has(residual_color(0.0, 1.5)), "green points");
        assert!(has(residual_color(5.0, 1.5)), "red points");
    }
}
