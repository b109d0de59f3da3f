//! Branch geometry: builds every branch of the tree from the drawn shape and the two
//! tortuosity amplitudes, resampled, rounded and tapered.

use nalgebra::Point3;

use super::arch::{arch_curve, bct_ctrl};
use super::curve::{
    Indexed, catmull_rom, catmull_rom_indexed, cumulative, lerp, nearest_arc, point_and_tangent,
    polyline_length, resample, round_um, split_at_ctrl,
};
use super::shape::{Carotid, Shape};
use super::tortuosity::coil;
use super::{AORTA_SPACING_MM, BRANCH_SPACING_MM};
use crate::model::{Branch, names};

impl Shape {
    /// Builds all branches with tortuosity amplitude scales `k_right`, `k_left` (mm of ICA
    /// displacement at the window's peak).
    pub(super) fn build(&self, k_right: f64, k_left: f64) -> Vec<Branch> {
        let mut out: Vec<Branch> = Vec::with_capacity(19);
        let r = &self.aorta_radii;
        // Aorta.
        let ascending = make_branch(
            names::ASCENDING_AORTA,
            None,
            &catmull_rom(&self.ascending_ctrl),
            AORTA_SPACING_MM,
            r[0],
        );
        let arch_dense = arch_curve(
            self.arch_center,
            self.arch_u,
            self.arch_half_span,
            self.arch_height,
        );
        let arch = make_branch(
            names::AORTIC_ARCH,
            Some(&ascending),
            &arch_dense,
            AORTA_SPACING_MM,
            r[1],
        );
        let lower = catmull_rom_indexed(&self.lower_aorta_ctrl);
        let (desc_dense, abd_dense) = split_at_ctrl(&lower, self.diaphragm_index);
        let desc = make_branch(
            names::DESCENDING_AORTA,
            Some(&arch),
            &desc_dense,
            AORTA_SPACING_MM,
            r[2],
        );
        let abd = make_branch(
            names::ABDOMINAL_AORTA,
            Some(&desc),
            &abd_dense,
            AORTA_SPACING_MM,
            r[3],
        );
        // Iliacs: common iliac, external iliac, common femoral per side.
        let mut iliac_branches = Vec::new();
        for (ctrl, cia, eia, cfa) in [
            (
                &self.iliac_right_ctrl,
                names::RIGHT_COMMON_ILIAC,
                names::RIGHT_EXTERNAL_ILIAC,
                names::RIGHT_COMMON_FEMORAL,
            ),
            (
                &self.iliac_left_ctrl,
                names::LEFT_COMMON_ILIAC,
                names::LEFT_EXTERNAL_ILIAC,
                names::LEFT_COMMON_FEMORAL,
            ),
        ] {
            let dense = catmull_rom_indexed(ctrl);
            let (cia_dense, rest) = split_at_ctrl(&dense, self.iliac_cuts.0);
            let rest = Indexed {
                points: rest,
                spp: dense.spp,
                offset: self.iliac_cuts.0,
            };
            let (eia_dense, cfa_dense) = split_at_ctrl(&rest, self.iliac_cuts.1);
            let b_cia = make_branch(cia, Some(&abd), &cia_dense, BRANCH_SPACING_MM, r[4]);
            let b_eia = make_branch(eia, Some(&b_cia), &eia_dense, BRANCH_SPACING_MM, r[5]);
            let b_cfa = make_branch(cfa, Some(&b_eia), &cfa_dense, BRANCH_SPACING_MM, r[6]);
            iliac_branches.push([b_cia, b_eia, b_cfa]);
        }
        // Great vessels.
        let arch_cum = cumulative(&arch.points_mm);
        let bct_dense = catmull_rom(&bct_ctrl(
            &arch.points_mm,
            &arch_cum,
            self.arch_center,
            self.bct_takeoff_mm,
            self.bct_end,
        ));
        let bct = make_child_at(
            names::BCT,
            &arch,
            self.bct_takeoff_mm,
            &bct_dense,
            self.bct_radius,
        );
        let rsa_ctrl: Vec<_> = std::iter::once(self.bct_end)
            .chain(self.rsa_offsets.iter().map(|o| self.bct_end + o))
            .collect();
        let rsa = make_branch(
            names::RSA,
            Some(&bct),
            &catmull_rom(&rsa_ctrl),
            BRANCH_SPACING_MM,
            self.rsa_radius,
        );
        let (rcca, rica, reca) = self.carotid_branches(
            &self.right,
            &bct,
            None,
            k_right,
            [names::RCCA, names::RICA, names::RECA],
        );
        let lcca_parent = if self.bovine { &bct } else { &arch };
        let lcca_takeoff = if self.bovine {
            // Recover the take-off arc length on the BCT from the control point.
            nearest_arc(&bct.points_mm, &self.left.cca_ctrl[0])
        } else {
            self.lcca_takeoff_mm
        };
        let (lcca, lica, leca) = self.carotid_branches(
            &self.left,
            lcca_parent,
            Some(lcca_takeoff),
            k_left,
            [names::LCCA, names::LICA, names::LECA],
        );
        let (lsa_origin, _) = point_and_tangent(&arch.points_mm, &arch_cum, self.lsa_takeoff_mm);
        let lsa_ctrl: Vec<_> = std::iter::once(lsa_origin)
            .chain(self.lsa_offsets.iter().map(|o| lsa_origin + o))
            .collect();
        let lsa = make_child_at(
            names::LSA,
            &arch,
            self.lsa_takeoff_mm,
            &catmull_rom(&lsa_ctrl),
            self.lsa_radius,
        );

        out.push(ascending);
        out.push(arch);
        out.push(desc);
        out.push(abd);
        for group in iliac_branches {
            out.extend(group);
        }
        out.push(bct);
        out.push(rsa);
        out.push(rcca);
        out.push(rica);
        out.push(reca);
        out.push(lcca);
        out.push(lica);
        out.push(leca);
        out.push(lsa);
        out
    }

    /// CCA, ICA and ECA of one side; the CCA takes off at `takeoff` on `parent` (its end if `None`).
    fn carotid_branches(
        &self,
        side: &Carotid,
        parent: &Branch,
        takeoff: Option<f64>,
        k: f64,
        names: [&str; 3],
    ) -> (Branch, Branch, Branch) {
        let mut ctrl = side.cca_ctrl.clone();
        let parent_cum = cumulative(&parent.points_mm);
        let takeoff = takeoff.unwrap_or(parent_cum[parent_cum.len() - 1]);
        let (start, _) = point_and_tangent(&parent.points_mm, &parent_cum, takeoff);
        ctrl[0] = start;
        let base = catmull_rom(&ctrl);
        let cca_dense = coil(&base, k * side.cca_share, side.cca_coil);
        let cca = make_child_at(names[0], parent, takeoff, &cca_dense, side.cca_radius);
        let bif = *cca.points_mm.last().unwrap_or(&start);
        let ica_ctrl = vec![
            bif,
            bif + (side.ica_end - bif) * 0.35 + side.ica_mid,
            bif + (side.ica_end - bif) * 0.7 + side.ica_mid * 0.5,
            side.ica_end,
        ];
        let ica_dense = coil(&catmull_rom(&ica_ctrl), k, side.ica_coil);
        let ica = make_branch(
            names[1],
            Some(&cca),
            &ica_dense,
            BRANCH_SPACING_MM,
            side.ica_radius,
        );
        let eca_ctrl: Vec<_> = std::iter::once(bif)
            .chain(side.eca_ctrl_offsets.iter().map(|o| bif + o))
            .collect();
        let eca = make_branch(
            names[2],
            Some(&cca),
            &catmull_rom(&eca_ctrl),
            BRANCH_SPACING_MM,
            side.eca_radius,
        );
        (cca, ica, eca)
    }
}

/// Resamples, rounds and tapers one branch that starts at its parent's last point.
pub(super) fn make_branch(
    name: &str,
    parent: Option<&Branch>,
    dense: &[Point3<f64>],
    spacing_mm: f64,
    radius: (f64, f64),
) -> Branch {
    let takeoff = parent.map(|p| polyline_length(&p.points_mm)).unwrap_or(0.0);
    finish_branch(name, parent, takeoff, dense, spacing_mm, radius)
}

/// Like [`make_branch`] for a branch taking off at arc length `takeoff` of `parent`.
pub(super) fn make_child_at(
    name: &str,
    parent: &Branch,
    takeoff: f64,
    dense: &[Point3<f64>],
    radius: (f64, f64),
) -> Branch {
    finish_branch(
        name,
        Some(parent),
        takeoff,
        dense,
        BRANCH_SPACING_MM,
        radius,
    )
}

pub(super) fn finish_branch(
    name: &str,
    parent: Option<&Branch>,
    takeoff: f64,
    dense: &[Point3<f64>],
    spacing_mm: f64,
    radius: (f64, f64),
) -> Branch {
    let mut points: Vec<Point3<f64>> = resample(dense, spacing_mm)
        .into_iter()
        .map(|p| Point3::new(round_um(p.x), round_um(p.y), round_um(p.z)))
        .collect();
    // Rounded down so an end take-off never exceeds the parent length by a rounding step.
    let takeoff = ((takeoff * 1000.0).floor() / 1000.0).max(0.0) + 0.0;
    if let Some(parent) = parent {
        // The first point is exactly the parent's centerline point at the take-off.
        let cum = cumulative(&parent.points_mm);
        let (p, _) = point_and_tangent(&parent.points_mm, &cum, takeoff);
        points[0] = Point3::new(round_um(p.x), round_um(p.y), round_um(p.z));
    }
    let cum = cumulative(&points);
    let length = cum[cum.len() - 1];
    let radii_mm = cum
        .iter()
        .map(|&s| round_um(lerp(radius.0, radius.1, s / length)))
        .collect();
    Branch {
        name: name.to_string(),
        parent: parent.map(|p| p.name.clone()),
        takeoff_mm: takeoff,
        points_mm: points,
        radii_mm,
    }
}
