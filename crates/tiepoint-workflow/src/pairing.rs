//! Making a pair is one explicit state: what has been clicked so far and what is awaited.
//! The 3-D view's picks, the map's clicks, the survey list's *pair* buttons and the GNSS
//! rover all feed the same [`Pairing`]; Esc clears it in one place.

/// The half-made pair.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Pairing {
    /// Nothing clicked.
    #[default]
    Idle,
    /// A point picked in the 3-D view (LiDAR frame, m), waiting for its reference.
    Cloud([f64; 3]),
    /// A place clicked on the map (WGS 84, degrees), waiting for its LiDAR point.
    Map {
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
    },
    /// A cloud pick and a map click: *Add pair from the two clicks* makes the pair.
    Both {
        /// The picked point, LiDAR frame, m.
        at: [f64; 3],
        /// Latitude of the map click, degrees.
        lat_deg: f64,
        /// Longitude of the map click, degrees.
        lon_deg: f64,
    },
    /// A surveyed point (by id) waiting for its pick in the 3-D view.
    AwaitingPick(String),
}

/// What a pick in the 3-D view did to the pairing.
#[derive(Clone, Debug, PartialEq)]
pub enum AfterPick {
    /// The pick is the pending cloud half (with a map click waiting: `true`).
    Pending {
        /// A map click is waiting too, so the two make a pair.
        with_map_click: bool,
    },
    /// The pick completes the surveyed point with this id.
    CompletesSurvey(String),
}

impl Pairing {
    /// The pending cloud pick.
    pub fn cloud(&self) -> Option<[f64; 3]> {
        match self {
            Self::Cloud(at) | Self::Both { at, .. } => Some(*at),
            _ => None,
        }
    }

    /// The pending map click, (lat, lon) in degrees.
    pub fn map(&self) -> Option<(f64, f64)> {
        match self {
            Self::Map { lat_deg, lon_deg }
            | Self::Both {
                lat_deg, lon_deg, ..
            } => Some((*lat_deg, *lon_deg)),
            _ => None,
        }
    }

    /// The surveyed point waiting for a pick.
    pub fn awaiting(&self) -> Option<&str> {
        match self {
            Self::AwaitingPick(id) => Some(id),
            _ => None,
        }
    }

    /// Both halves of a pair from clicks are there.
    pub fn is_complete(&self) -> bool {
        matches!(self, Self::Both { .. })
    }

    /// A point was picked in the 3-D view.
    pub fn picked(&mut self, at: [f64; 3]) -> AfterPick {
        match std::mem::take(self) {
            Self::AwaitingPick(id) => AfterPick::CompletesSurvey(id),
            Self::Map { lat_deg, lon_deg }
            | Self::Both {
                lat_deg, lon_deg, ..
            } => {
                *self = Self::Both {
                    at,
                    lat_deg,
                    lon_deg,
                };
                AfterPick::Pending {
                    with_map_click: true,
                }
            }
            Self::Idle | Self::Cloud(_) => {
                *self = Self::Cloud(at);
                AfterPick::Pending {
                    with_map_click: false,
                }
            }
        }
    }

    /// A place was clicked on the map. A survey point waiting for a pick gives way to it:
    /// its id is returned so the window can say so.
    pub fn map_clicked(&mut self, lat_deg: f64, lon_deg: f64) -> Option<String> {
        let stopped = self.awaiting().map(str::to_string);
        *self = match self.cloud() {
            Some(at) => Self::Both {
                at,
                lat_deg,
                lon_deg,
            },
            None => Self::Map { lat_deg, lon_deg },
        };
        stopped
    }

    /// Takes the cloud pick (used by a pair); a map click waiting beside it stays.
    pub fn take_cloud(&mut self) -> Option<[f64; 3]> {
        match std::mem::take(self) {
            Self::Cloud(at) => Some(at),
            Self::Both {
                at,
                lat_deg,
                lon_deg,
            } => {
                *self = Self::Map { lat_deg, lon_deg };
                Some(at)
            }
            other => {
                *self = other;
                None
            }
        }
    }

    /// Esc: drops whatever was pending.
    pub fn clear(&mut self) {
        *self = Self::Idle;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pick_and_a_map_click_in_either_order_make_both() {
        let mut a = Pairing::Idle;
        assert_eq!(
            a.picked([1.0, 2.0, 3.0]),
            AfterPick::Pending {
                with_map_click: false
            }
        );
        a.map_clicked(39.5, -119.8);
        let mut b = Pairing::Idle;
        b.map_clicked(39.5, -119.8);
        assert_eq!(
            b.picked([1.0, 2.0, 3.0]),
            AfterPick::Pending {
                with_map_click: true
            }
        );
        assert_eq!(a, b);
        assert!(a.is_complete());
        assert_eq!(a.cloud(), Some([1.0, 2.0, 3.0]));
        assert_eq!(a.map(), Some((39.5, -119.8)));
    }

    #[test]
    fn a_survey_point_waiting_is_completed_by_the_next_pick() {
        let mut p = Pairing::AwaitingPick("R1".into());
        assert_eq!(p.picked([0.0; 3]), AfterPick::CompletesSurvey("R1".into()));
        assert_eq!(p, Pairing::Idle);
    }

    #[test]
    fn a_map_click_says_which_survey_point_stopped_waiting_and_a_used_pick_leaves_the_click() {
        let mut p = Pairing::AwaitingPick("R3".into());
        assert_eq!(p.map_clicked(1.0, 2.0).as_deref(), Some("R3"));
        p.picked([1.0; 3]);
        assert_eq!(p.take_cloud(), Some([1.0; 3]));
        assert_eq!(p.map(), Some((1.0, 2.0)), "the map click stays");
    }

    #[test]
    fn a_new_pick_replaces_the_old_one_and_clear_drops_all() {
        let mut p = Pairing::Idle;
        p.picked([1.0; 3]);
        p.picked([2.0; 3]);
        assert_eq!(p.cloud(), Some([2.0; 3]));
        p.map_clicked(1.0, 2.0);
        p.clear();
        assert_eq!(p, Pairing::Idle);
    }
}
