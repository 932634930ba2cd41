// A tile's pixels: where their samples fall, the camera packets that trace them (TileTracer, tile.h), and
// each pixel's mean, variance and AOVs from the sums of its samples. render.cpp runs TileRenderer<false>
// over the image's tiles; explain.cpp runs TileRenderer<true> on one pixel, the same samples recorded.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "camera.h"
#include "sampler.h"
#include "scene.h"
#include "simd.h"
#include "tile.h"

namespace wt {
namespace {

constexpr int kTile = 16;

template <bool kRecord>
struct TileRenderer : TileTracer<kRecord> {
    using Base = TileTracer<kRecord>;
    using Base::Base;
    using Base::acc;
    using Base::counts;
    using Base::pick_lane;
    using Base::rec;
    using Base::s;
    using Base::trace_camera;

    // A pixel's sums over its samples (a trivial type: zeroed with memset, value-initialised to zeros).
    struct PixelSums {
        double sum[3], sum2[3], refl, refr, occ;
        double csum[kComponents][3], csum2[kComponents][3];
        unsigned used;  // the components any of the pixel's samples has (bit q)
    };
    std::vector<PixelSums> sums;  // a tile's pixels, where a pixel's samples span packets
    // The outputs the caller asked for (a null buffer is not asked for: no sums or writes for it).
    bool want_var = true, want_aovs = true, want_comps = true;
    // The tile's spp as a double and the reciprocals write_pixel multiplies by (set by render_tile).
    double n_ = 1, inv_n_ = 1, inv_var_ = 0;
    // The render's cancel flag, looked at before each pixel (whole packets) or packet: at high spp one
    // tile is seconds of work, and Ctrl-C must not wait for it. What a stopped tile wrote is never used.
    const std::atomic<bool>* stop = nullptr;
    bool stopped() const { return stop && stop->load(std::memory_order_relaxed); }
    std::vector<uint64_t> keys;  // per pixel of the tile: its generator's seed
    std::vector<int> order;      // the tile's pixels in the order their samples are traced
    std::vector<int> order_x, order_y;  // and their image coordinates
    std::vector<double> strata_x, strata_y;  // per sample index: its stratum's corner (or centre)

    // Camera packets of whole pixels (spp a multiple of kLanes) walk a list of leaves, not the tree: those
    // that the frustum of their kCell x kCell cell of pixels may reach (packet.h), which gives the same hits
    // in fewer box tests (mesh_knot at 16 spp: 7.8 a packet against 21.7, and no stack). A cell's list is
    // made when its first pixel is traced, from the tile's own list, which is made from the tree: about 2.6
    // node tests a pixel at 16 spp, shared by a cell's packets. At fewer samples a pixel the lists cost
    // more than they save (4 spp: 4-7 % slower on mesh_knot, hard_shadow and cornell_box), and the tree
    // walk stays. Where a list would be long (a dense mesh: many leaves in one cell's view) it is given up
    // on and the tree walked: past kTileNodes nodes visited or kTileLeaves leaves for a tile (per packet of
    // each pixel), or kCellLeaves for a cell; at these bounds a 1M-triangle mesh renders as fast as with the
    // tree alone, and mesh_knot keeps lists for 85 % of its camera packets.
    static constexpr int kCell = 4;
    static constexpr int kTileNodes = 512, kTileLeaves = 128, kCellLeaves = 24;
    LeafList tile_list;
    std::vector<LeafList> cells;
    std::vector<char> cell_made;

    // The frustum leaves of raster rectangle [rx0, rx1] x [ry0, ry1] (padded by 0.01 pixel: every sample
    // point of its pixels, and the rounding of their rays), in the walk's order for the octant of its
    // centre ray; from: the list of an enclosing rectangle, or null for the whole tree.
    void frustum_list(double rx0, double ry0, double rx1, double ry1, const LeafList* from, LeafList& out) const {
        const Camera& c = s.camera;
        auto dir = [&](double px, double py) { return camera_direction(c, px, py); };
        constexpr double pad = 0.01;
        const Vec3 corners[4] = {dir(rx0 - pad, ry0 - pad), dir(rx1 + pad, ry0 - pad), dir(rx1 + pad, ry1 + pad),
                                 dir(rx0 - pad, ry1 + pad)};
        if (from) {
            filter_leaves(s.bvh, c.eye, corners, *from, kCellLeaves, out);
        } else {
            const Vec3 m = dir(0.5 * (rx0 + rx1), 0.5 * (ry0 + ry1));
            frustum_leaves(s.bvh, c.eye, corners, unsigned(m.x < 0) | unsigned(m.y < 0) << 1 | unsigned(m.z < 0) << 2,
                           kTileNodes * (s.settings.spp / kLanes), kTileLeaves * (s.settings.spp / kLanes), out);
        }
    }

    void render_tile(int x0, int y0, int x1, int y1, const Outputs& out) {
        const Settings& st = s.settings;
        const Camera& c = s.camera;
        const int tw = x1 - x0, th = y1 - y0, npix = tw * th, spp = st.spp;
        const int k = static_cast<int>(std::lround(std::sqrt(static_cast<double>(spp))));
        const bool square = k * k == spp;
        want_var = out.variance != nullptr;
        want_aovs = out.shape_id != nullptr;
        want_comps = out.components != nullptr;
        n_ = spp;
        inv_n_ = 1.0 / n_;
        inv_var_ = n_ > 1 ? 1.0 / ((n_ - 1) * n_) : 0.0;
        keys.resize(npix);
        for (int j = 0; j < (st.jittered ? npix : 0); ++j) {  // (centres draw nothing)
            const uint64_t pix = static_cast<uint64_t>(y0 + j / tw) * c.width + (x0 + j % tw);
            keys[j] = mix64(st.seed ^ mix64((st.faults & kSharedSequence) ? 0 : pix));
        }
        // Samples in pixel-major order, kLanes at a time: a packet is the samples of one pixel (or of a few
        // neighbouring ones at low spp), which are as coherent as rays get. Each pixel's generator runs
        // through its samples in order.
        const int64_t total = static_cast<int64_t>(npix) * spp;
        // Each sample's offset in the pixel before jitter, in units of a stratum: centres are Mitsuba's
        // unjittered stratified points; jittered samples add a uniform point in [0, 1)^2 of the stratum, or
        // of the whole pixel when spp is not a square.
        const bool strata = !st.jittered || square;
        const int side = strata ? k : 1;
        const V strata_side(static_cast<double>(side));
        // x / side: for a power-of-two side (spp 1, 4, 16, 64, 256) the product by 1 / side is the same
        // double and costs a fraction of the division.
        const bool pow2_side = (side & (side - 1)) == 0;
        const V inv_side(1.0 / side);
        auto in_strata = [&](const V& f) { return pow2_side ? f * inv_side : f / strata_side; };
        strata_x.resize(spp);
        strata_y.resize(spp);
        for (int i = 0; i < spp; ++i) {
            const double centre = st.jittered ? 0.0 : 0.5;
            strata_x[i] = strata ? i % k + centre : 0.0;
            strata_y[i] = strata ? i / k + centre : 0.0;
        }
        if (spp % kLanes == 0) {  // whole packets per pixel: sums stay in vectors until the pixel is done
            alignas(64) double px[kLanes], py[kLanes], u[kLanes], v[kLanes];
            alignas(64) uint64_t z[kLanes];
            const bool lists = st.frustum_lists;
            const int cw = (tw + kCell - 1) / kCell, ncells = cw * ((th + kCell - 1) / kCell);
            if (lists) {
                frustum_list(x0, y0, x1, y1, nullptr, tile_list);
                cells.resize(ncells);
                cell_made.assign(ncells, 0);
            }
            for (int j = 0; j < npix; ++j) {
                if (stopped()) return;
                const double x = x0 + j % tw, y = y0 + j / tw;
                if (lists) {
                    const int cx = (j % tw) / kCell, cy = (j / tw) / kCell, ci = cy * cw + cx;
                    if (!cell_made[ci]) {
                        cell_made[ci] = 1;
                        frustum_list(x0 + cx * kCell, y0 + cy * kCell, std::min(x1, x0 + (cx + 1) * kCell),
                                     std::min(y1, y0 + (cy + 1) * kCell), &tile_list, cells[ci]);
                        if ((st.faults & kFrustumDropLeaf) && !cells[ci].leaves.empty()) cells[ci].leaves.pop_back();
                    }
                    this->cam_list = &cells[ci];
                }
                V3 sum = V3::splat(0, 0, 0), sum2 = sum;
                // The components' sums are kept only from the pixel's first packet with light other than
                // direct (split): until then each sample's value is its direct component, so sum and sum2
                // are the direct sums, and most pixels never need the others.
                V3 csum[kComponents], csum2[kComponents];
                bool split = false;
                unsigned used_px = 0;
                V occ(0.0);
                int refl = 0, refr = 0;
                for (int i0 = 0; i0 < spp; i0 += kLanes) {
                    V fx = V::loadu(&strata_x[i0]), fy = V::loadu(&strata_y[i0]);
                    if (st.jittered) {
                        // Sample i uses outputs 2i and 2i + 1 of the pixel's generator.
                        const uint64_t z0 = keys[j] + (2 * static_cast<uint64_t>(i0) + 1) * kGamma;
                        for (int l = 0; l < kLanes; ++l) z[l] = z0 + static_cast<uint64_t>(2 * l) * kGamma;
                        uniforms(z, u, v);
                        if (st.faults) plant_sampler_faults(st.faults, u, v);
                        fx = fx + V::load(u);
                        fy = fy + V::load(v);
                    }
                    (V(x) + in_strata(fx)).store(px);
                    (V(y) + in_strata(fy)).store(py);
                    if (out.points) {  // the very points traced below
                        const size_t base = out.index(static_cast<int>(x), static_cast<int>(y)) * spp + i0;
                        for (int l = 0; l < kLanes; ++l) {
                            out.points[2 * (base + l)] = px[l];
                            out.points[2 * (base + l) + 1] = py[l];
                        }
                    }
                    if constexpr (kRecord) {
                        int ls[kLanes];
                        for (int l = 0; l < kLanes; ++l) ls[l] = i0 + l;
                        pick_lane(static_cast<int>(x), static_cast<int>(y), ls, kLanes);
                    }
                    trace_camera(px, py, kLanes);
                    const V3 L = V3::load(acc.L[0], acc.L[1], acc.L[2]);
                    const V3 before = sum, before2 = sum2;
                    // The squares are fused into their sums explicitly (fmadd, simd.h): GCC fuses a product
                    // and a sum or not by the code around them, and the variances must not move with it.
                    sum = sum + L;
                    sum2 = V3(fmadd(L.x, L.x, sum2.x), fmadd(L.y, L.y, sum2.y), fmadd(L.z, L.z, sum2.z));
                    used_px |= acc.used;
                    if (want_comps && (acc.used & ~1u)) {
                        if (!split) {  // the sums so far are those of direct light (adding zeros is exact)
                            split = true;
                            csum[0] = before;
                            csum2[0] = before2;
                            for (int q = 1; q < kComponents; ++q) csum[q] = csum2[q] = V3::splat(0, 0, 0);
                        }
                        for (unsigned used = acc.used; used; used &= used - 1) {
                            const int q = __builtin_ctz(used);
                            const V3 C = V3::load(acc.C[q][0], acc.C[q][1], acc.C[q][2]);
                            csum[q] = csum[q] + C;
                            csum2[q] = V3(fmadd(C.x, C.x, csum2[q].x), fmadd(C.y, C.y, csum2[q].y),
                                          fmadd(C.z, C.z, csum2[q].z));
                        }
                    } else if (want_comps && acc.used && split) {  // direct alone is the sample itself
                        csum[0] = csum[0] + L;
                        csum2[0] = V3(fmadd(L.x, L.x, csum2[0].x), fmadd(L.y, L.y, csum2[0].y),
                                      fmadd(L.z, L.z, csum2[0].z));
                    }
                    occ = occ + V::load(acc.occluded);
                    refl += popcount(acc.reflection);
                    refr += popcount(acc.refraction);
                    if (i0 == 0 && want_aovs) {  // a pixel's AOVs are its first sample's
                        const size_t pix = out.index(static_cast<int>(x), static_cast<int>(y));
                        out.shape_id[pix] = acc.shape[0];
                        out.material[pix] = acc.material[0];
                    }
                }
                PixelSums ps;
                ps.sum[0] = reduce_add(sum.x); ps.sum[1] = reduce_add(sum.y); ps.sum[2] = reduce_add(sum.z);
                ps.sum2[0] = reduce_add(sum2.x); ps.sum2[1] = reduce_add(sum2.y); ps.sum2[2] = reduce_add(sum2.z);
                ps.used = used_px;
                // The others are not read (write_pixel): direct light alone is the pixel itself.
                for (unsigned used = used_px == 1u || !want_comps ? 0u : used_px; used; used &= used - 1) {
                    const int q = __builtin_ctz(used);
                    ps.csum[q][0] = reduce_add(csum[q].x); ps.csum[q][1] = reduce_add(csum[q].y);
                    ps.csum[q][2] = reduce_add(csum[q].z);
                    ps.csum2[q][0] = reduce_add(csum2[q].x); ps.csum2[q][1] = reduce_add(csum2[q].y);
                    ps.csum2[q][2] = reduce_add(csum2[q].z);
                }
                ps.refl = refl;
                ps.refr = refr;
                ps.occ = reduce_add(occ);
                write_pixel(out.index(static_cast<int>(x), static_cast<int>(y)), ps, out);
            }
            this->cam_list = nullptr;
            return;
        }
        // Pixels in blocks of about kLanes / spp (4 x 4 at spp 1, 2 x 2 at spp 4), row by row inside a block:
        // a packet then covers a square patch rather than a strip of a row, and its rays part ways later.
        // Each pixel's samples stay consecutive and in order, so the sums are those of any other order.
        const int per = std::max(1, kLanes / spp);
        const int bw = per >= 16 ? 4 : (per >= 4 ? 2 : per), bh = per >= 16 ? 4 : (per >= 8 ? 4 : (per >= 4 ? 2 : 1));
        order.resize(npix);
        order_x.resize(npix);
        order_y.resize(npix);
        for (int by = 0, o = 0; by < th; by += bh)
            for (int bx = 0; bx < tw; bx += bw)
                for (int y = by; y < std::min(th, by + bh); ++y)
                    for (int x = bx; x < std::min(tw, bx + bw); ++x, ++o) {
                        order[o] = y * tw + x;
                        order_x[o] = x0 + x;
                        order_y[o] = y0 + y;
                    }
        // spp 1, 2, 4 and 8: every packet holds whole pixels, whose sums are made and written packet by
        // packet. Otherwise a pixel's samples may span packets: sums for the tile.
        const bool whole_pixels = kLanes % spp == 0;
        PixelSums packet_sums[kLanes];
        if (!whole_pixels) {
            sums.resize(npix);
            std::memset(static_cast<void*>(sums.data()), 0, sizeof(PixelSums) * npix);
        }
        int jo = 0, i = 0;  // the next lane's pixel (order[jo] in the tile) and sample
        alignas(64) double px[kLanes], py[kLanes], fx[kLanes], fy[kLanes], u[kLanes], v[kLanes];
        alignas(64) uint64_t z[kLanes] = {};
        int lane_pixel[kLanes], lane_sample[kLanes], lane_x[kLanes], lane_y[kLanes];
        for (int64_t q0 = 0; q0 < total; q0 += kLanes) {
            if (stopped()) return;
            const int n = static_cast<int>(std::min<int64_t>(kLanes, total - q0));
            // Lane l traces sample smp of the pixel at order[o].
            auto set_lane = [&](int l, int o, int smp) {
                fx[l] = strata_x[smp];
                fy[l] = strata_y[smp];
                lane_x[l] = order_x[o];
                lane_y[l] = order_y[o];
                px[l] = lane_x[l];
                py[l] = lane_y[l];
                lane_pixel[l] = order[o];
                lane_sample[l] = smp;
                if (st.jittered) z[l] = keys[order[o]] + (2 * static_cast<uint64_t>(smp) + 1) * kGamma;
            };
            if (whole_pixels) {  // lane l: sample l % spp of the packet's pixel l / spp (spp a power of two)
                const int sh = __builtin_ctz(static_cast<unsigned>(spp));
                for (int l = 0; l < n; ++l) set_lane(l, jo + (l >> sh), l & (spp - 1));
                jo += n >> sh;
            } else {
                for (int l = 0; l < n; ++l) {
                    set_lane(l, jo, i);
                    if (++i == spp) {
                        i = 0;
                        ++jo;
                    }
                }
            }
            for (int l = n; l < kLanes; ++l) {
                px[l] = px[0]; py[l] = py[0]; fx[l] = fx[0]; fy[l] = fy[0]; z[l] = z[0];
            }
            if (st.jittered) {
                uniforms(z, u, v);
                if (st.faults) plant_sampler_faults(st.faults, u, v);
                (V::load(fx) + V::load(u)).store(fx);
                (V::load(fy) + V::load(v)).store(fy);
            }
            (V::load(px) + in_strata(V::load(fx))).store(px);
            (V::load(py) + in_strata(V::load(fy))).store(py);
            if (out.points) {  // the very points traced below
                for (int l = 0; l < n; ++l) {
                    const size_t pix = out.index(lane_x[l], lane_y[l]);
                    out.points[2 * (pix * spp + lane_sample[l])] = px[l];
                    out.points[2 * (pix * spp + lane_sample[l]) + 1] = py[l];
                }
            }
            if constexpr (kRecord) {
                // A packet may hold several pixels: only lanes of the wanted pixel are candidates.
                int ls[kLanes];
                for (int l = 0; l < n; ++l) ls[l] = (lane_x[l] == rec->x && lane_y[l] == rec->y) ? lane_sample[l] : -1;
                pick_lane(rec->x, rec->y, ls, n);
            }
            trace_camera(px, py, n);
            if (spp == 1) {  // a pixel is its one sample
                write_samples(n, lane_x, lane_y, out);
                continue;
            }
            // A pixel held by this packet alone whose samples saw direct light only has that component as
            // its image (write_pixel): its component sums are not needed.
            const bool comp_sums = want_comps && !(whole_pixels && acc.used == 1u);
            if (whole_pixels) {  // the sums of the packet's pixels start at zero (those that are read)
                const int pixels = n / spp;
                for (int k = 0; k < pixels; ++k) {
                    PixelSums& ps = packet_sums[k];
                    for (int ch = 0; ch < 3; ++ch) ps.sum[ch] = ps.sum2[ch] = 0.0;
                    ps.refl = ps.refr = ps.occ = 0.0;
                    ps.used = 0;
                    if (comp_sums)
                        for (unsigned used = acc.used; used; used &= used - 1)
                            for (int q = __builtin_ctz(used), ch = 0; ch < 3; ++ch) ps.csum[q][ch] = ps.csum2[q][ch] = 0.0;
                }
            }
            for (int l = 0; l < n; ++l) {  // into the pixels' sums
                const double L[3] = {acc.L[0][l], acc.L[1][l], acc.L[2][l]};
                PixelSums& ps = whole_pixels ? packet_sums[l / spp] : sums[lane_pixel[l]];
                for (int ch = 0; ch < 3; ++ch) { ps.sum[ch] += L[ch]; ps.sum2[ch] += L[ch] * L[ch]; }
                ps.used |= acc.used;
                if (comp_sums)
                    for (unsigned used = acc.used; used; used &= used - 1)
                        for (int q = __builtin_ctz(used), ch = 0; ch < 3; ++ch) {
                            const double C = acc.C[q][ch][l];
                            ps.csum[q][ch] += C;
                            ps.csum2[q][ch] += C * C;
                        }
                ps.refl += (acc.reflection >> l) & 1u;
                ps.refr += (acc.refraction >> l) & 1u;
                ps.occ += acc.occluded[l];
            }
            if (want_aovs)
                for (int l = 0; l < n; ++l) {
                    if (lane_sample[l] != 0) continue;  // a pixel's AOVs are its first sample's
                    const size_t pix = out.index(lane_x[l], lane_y[l]);
                    out.shape_id[pix] = acc.shape[l];
                    out.material[pix] = acc.material[l];
                }
            if (whole_pixels)
                for (int l = 0; l < n; l += spp) write_pixel(out.index(lane_x[l], lane_y[l]), packet_sums[l / spp], out);
        }
        if (!whole_pixels)
            for (int jo2 = 0; jo2 < npix; ++jo2)
                write_pixel(out.index(order_x[jo2], order_y[jo2]), sums[order[jo2]], out);
    }

    // At one sample a pixel, lanes 0 .. n - 1 of the packet just traced are pixels (lx, ly), written as
    // write_pixel writes sums of one sample: the mean (0 + L) * 1 is 0 + L; the variance (times 1 / 0 = 0)
    // is zero, not written (a finite L whose square is not is beyond float32 itself: overflowed all the
    // same); a component is 0 + its value, or the pixel where direct light is all there is; the AOV
    // fractions are the sample's own.
    void write_samples(int n, const int* lx, const int* ly, const Outputs& out) {
        const size_t plane = out_pixels(out) * 3;
        for (int l = 0; l < n; ++l) {
            const size_t pix = out.index(lx[l], ly[l]);
            float* img = out.image + 3 * pix;
            bool overflow = false;
            for (int ch = 0; ch < 3; ++ch) {
                img[ch] = static_cast<float>(0.0 + acc.L[ch][l]);
                overflow |= !std::isfinite(img[ch]);
            }
            counts.overflowed += overflow;
            if (want_comps) {
                if (acc.used == 1u) {
                    for (int ch = 0; ch < 3; ++ch) out.components[3 * pix + ch] = img[ch];
                } else {
                    for (unsigned used = acc.used; used; used &= used - 1) {
                        const int q = __builtin_ctz(used);
                        float* cm = out.components + q * plane + 3 * pix;
                        for (int ch = 0; ch < 3; ++ch) cm[ch] = static_cast<float>(0.0 + acc.C[q][ch][l]);
                    }
                }
            }
            if (want_aovs) {
                out.shape_id[pix] = acc.shape[l];
                out.material[pix] = acc.material[l];
                if ((acc.reflection >> l) & 1u) out.reflection[pix] = 1.0f;
                if ((acc.refraction >> l) & 1u) out.refraction[pix] = 1.0f;
                const float occ = static_cast<float>(0.0 + acc.occluded[l]);
                if (occ != 0.0f) out.occluded[pix] = occ;
            }
        }
    }

    // A pixel's mean, the variance of the mean, and the AOV fractions, from its sums: only the outputs asked
    // for are written.
    void write_pixel(size_t pix, const PixelSums& ps, const Outputs& out) {
        const double n = n_, inv_n = inv_n_, inv_var = inv_var_;
        const size_t plane = out_pixels(out) * 3;
        // Multiplications by the reciprocals: twelve means and variances a pixel (the image and its three
        // components), where divisions showed up in profiles of cheap scenes.
        // A zero is not written (variances, AOV fractions): the buffers come zero-filled (scene.h), and
        // untouched pages of them are never faulted in (at one sample a pixel, every variance is zero).
        auto put = [](float& dst, float v) {
            if (v != 0.0f) dst = v;
        };
        auto mean_var = [&](double sum, double sum2, float& mean_out, float& var_out) {
            const double mean = sum * inv_n;
            mean_out = static_cast<float>(mean);
            // One rounding for sum2 - n mean^2, spelt out: GCC fuses it or not by the code around it.
            var_out = static_cast<float>(std::max(0.0, fmadd(-(n * mean), mean, sum2)) * inv_var);
        };
        float* img = out.image + 3 * pix;
        float var[3];
        for (int ch = 0; ch < 3; ++ch) mean_var(ps.sum[ch], ps.sum2[ch], img[ch], var[ch]);
        if (want_var)
            for (int ch = 0; ch < 3; ++ch) put(out.variance[3 * pix + ch], var[ch]);
        // Finite doubles can still be beyond float32 (or their squares beyond double): counted, and
        // refused by tracer.render, never passed on silently as Inf. A component is at most its pixel.
        bool overflow = false;
        for (int ch = 0; ch < 3; ++ch) overflow |= !std::isfinite(img[ch]) || !std::isfinite(var[ch]);
        counts.overflowed += overflow;
        if (want_comps) {
            const bool comp_var = out.component_variance != nullptr;
            for (int q = 0; q < kComponents; ++q) {
                float* cm = out.components + q * plane + 3 * pix;
                float* cv = comp_var ? out.component_variance + q * plane + 3 * pix : nullptr;
                if (!((ps.used >> q) & 1u)) {
                    continue;  // the buffers come zero-filled (scene.h): a component without light is not written
                } else if (ps.used == 1u) {  // direct light alone: the pixel itself
                    for (int ch = 0; ch < 3; ++ch) cm[ch] = img[ch];
                    if (cv)
                        for (int ch = 0; ch < 3; ++ch) put(cv[ch], var[ch]);
                } else {
                    for (int ch = 0; ch < 3; ++ch) {
                        float cvar;
                        mean_var(ps.csum[q][ch], ps.csum2[q][ch], cm[ch], cvar);
                        if (cv) put(cv[ch], cvar);
                    }
                }
            }
        }
        if (want_aovs) {
            put(out.reflection[pix], static_cast<float>(ps.refl * inv_n));
            put(out.refraction[pix], static_cast<float>(ps.refr * inv_n));
            put(out.occluded[pix], static_cast<float>(ps.occ * inv_n));
        }
    }

    size_t out_pixels(const Outputs& out) const {
        return static_cast<size_t>(out.w) * static_cast<size_t>(out.h);
    }
};

}  // namespace
}  // namespace wt
