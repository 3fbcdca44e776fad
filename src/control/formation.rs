//! Team formations: where in the goal region each robot goes.
//!
//! A team goal is one point, but six robots cannot all stand on it. When a
//! whole team is first seen (and again when its goal changes) its shape is
//! taken: every member's offset from the team's centroid. Each robot's
//! target is one of those offsets added to the goal — the formation shifted
//! to the goal, as in the dissertation's crossroad. Robots may arrive in a
//! different order than they left (teams turn while passing each other), so
//! slots are reassigned greedily by distance whenever that shortens the
//! team's total way by more than [`REASSIGN_GAIN`]; otherwise robots would
//! have to push through their teammates to reach their original slots.

use crate::geometry::Vec2;

/// Least reduction of a team's summed distance to its slots that makes the
/// slots change hands, metres (hysteresis against swapping back and forth).
pub const REASSIGN_GAIN: f64 = 0.05;

/// The formations of every team.
#[derive(Debug, Clone)]
pub struct Formations {
    members: Vec<Vec<usize>>,
    /// Per team: the offsets from the goal, once known.
    shapes: Vec<Option<Vec<Vec2>>>,
    /// Per robot: its slot in its team's shape.
    slot: Vec<usize>,
    team: Vec<usize>,
}

impl Formations {
    /// Formations of robots in `teams` (team index per robot) over `team_count` teams.
    pub fn new(teams: &[usize], team_count: usize) -> Self {
        let mut members = vec![Vec::new(); team_count];
        let mut slot = vec![0; teams.len()];
        for (i, &t) in teams.iter().enumerate() {
            if let Some(m) = members.get_mut(t) {
                slot[i] = m.len();
                m.push(i);
            }
        }
        Self {
            shapes: vec![None; team_count],
            members,
            slot,
            team: teams.to_vec(),
        }
    }

    /// Forget a team's shape (its goal moved): it is taken again from the
    /// next positions.
    pub fn reset(&mut self, team: usize) {
        if let Some(s) = self.shapes.get_mut(team) {
            *s = None;
        }
    }

    /// Take the shape of every team that has none and whose members all
    /// have a position, then reassign slots where that pays. `target(i, offset)`
    /// is where robot `i` would go for an offset (the goal plus the offset,
    /// kept inside the arena).
    pub fn update(&mut self, positions: &[Option<Vec2>], target: impl Fn(usize, Vec2) -> Vec2) {
        for team in 0..self.members.len() {
            let members = &self.members[team];
            if members.is_empty() {
                continue;
            }
            let Some(q) = members.iter().map(|&i| positions[i]).collect::<Option<Vec<Vec2>>>() else {
                continue;
            };
            let Some(shape) = &self.shapes[team] else {
                let centroid = q.iter().sum::<Vec2>() / q.len() as f64;
                self.shapes[team] = Some(q.iter().map(|p| p - centroid).collect());
                for (k, &i) in members.iter().enumerate() {
                    self.slot[i] = k;
                }
                continue;
            };
            let places: Vec<Vec<f64>> = members
                .iter()
                .zip(&q)
                .map(|(&i, p)| shape.iter().map(|&o| (target(i, o) - p).norm()).collect())
                .collect();
            let current: f64 = (0..members.len()).map(|k| places[k][self.slot[members[k]]]).sum();
            let (greedy, total) = greedy_assignment(&places);
            if total + REASSIGN_GAIN < current {
                for (k, &i) in members.iter().enumerate() {
                    self.slot[i] = greedy[k];
                }
            }
        }
    }

    /// Robot `i`'s offset from its team goal (zero until the shape is known).
    pub fn offset(&self, i: usize) -> Vec2 {
        self.shapes
            .get(self.team[i])
            .and_then(|s| s.as_ref())
            .and_then(|s| s.get(self.slot[i]).copied())
            .unwrap_or_else(Vec2::zeros)
    }
}

/// Assign rows to columns of a square cost matrix, cheapest pair first;
/// returns the column of each row and the summed cost.
fn greedy_assignment(cost: &[Vec<f64>]) -> (Vec<usize>, f64) {
    let n = cost.len();
    let mut pairs: Vec<(f64, usize, usize)> = (0..n).flat_map(|r| (0..n).map(move |c| (cost[r][c], r, c))).collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut col = vec![usize::MAX; n];
    let mut taken = vec![false; n];
    let mut total = 0.0;
    for (c_cost, r, c) in pairs {
        if col[r] == usize::MAX && !taken[c] {
            col[r] = c;
            taken[c] = true;
            total += c_cost;
        }
    }
    (col, total)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64, y: f64) -> Option<Vec2> {
        Some(Vec2::new(x, y))
    }

    #[test]
    fn shape_taken_once_the_team_is_seen_and_shifted_to_the_goal() {
        let mut f = Formations::new(&[0, 0, 1], 2);
        let goal = Vec2::new(2.0, 0.0);
        f.update(&[at(0.0, 0.0), None, at(5.0, 5.0)], |_, o| goal + o);
        assert_eq!(f.offset(0), Vec2::zeros(), "team 0 not complete yet");
        assert_eq!(f.offset(2), Vec2::zeros(), "a lone robot is its own centroid");
        f.update(&[at(0.0, 0.0), at(0.0, 1.0), at(5.0, 5.0)], |_, o| goal + o);
        assert_eq!(f.offset(0), Vec2::new(0.0, -0.5));
        assert_eq!(f.offset(1), Vec2::new(0.0, 0.5));
    }

    #[test]
    fn slots_change_hands_when_the_team_arrives_turned_round() {
        let mut f = Formations::new(&[0, 0], 1);
        let goal = Vec2::new(10.0, 0.0);
        f.update(&[at(0.0, -1.0), at(0.0, 1.0)], |_, o| goal + o);
        // Robot 0 (slot below) now comes in above: swapping saves ~4 m.
        f.update(&[at(9.0, 1.0), at(9.0, -1.0)], |_, o| goal + o);
        assert_eq!(f.offset(0), Vec2::new(0.0, 1.0));
        assert_eq!(f.offset(1), Vec2::new(0.0, -1.0));
        // A small gain does not swap them back.
        f.update(&[at(9.0, 0.01), at(9.0, -0.01)], |_, o| goal + o);
        assert_eq!(f.offset(0), Vec2::new(0.0, 1.0));
        // The goal moves: the shape is taken again from where they stand.
        f.reset(0);
        f.update(&[at(9.0, 0.5), at(9.0, -0.5)], |_, o| goal + o);
        assert_eq!(f.offset(0), Vec2::new(0.0, 0.5));
    }
}
