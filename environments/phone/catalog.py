"""The fixed world the synthetic apps draw from: people, places, products, songs.

Per-seed worlds pick and shuffle from these lists (see each app's ``world``), so a task
instantiated with a seed always sees the same contacts, threads, events and cart.
"""

from __future__ import annotations

PEOPLE: tuple[tuple[str, str], ...] = (
    ("Rick", "Sanchez"), ("Morty", "Smith"), ("Alice", "Nguyen"), ("Bob", "Okafor"),
    ("Carmen", "Diaz"), ("David", "Kim"), ("Elena", "Petrova"), ("Farid", "Haddad"),
    ("Grace", "Liu"), ("Hannah", "Schmidt"), ("Ivan", "Horvat"), ("Julia", "Rossi"),
    ("Kenji", "Tanaka"), ("Laura", "Bennett"), ("Mateo", "Silva"), ("Nora", "Jensen"),
    ("Omar", "Farouk"), ("Priya", "Sharma"), ("Quentin", "Moreau"), ("Rosa", "Alvarez"),
    ("Sam", "Taylor"), ("Tara", "Walsh"), ("Umar", "Bello"), ("Vera", "Novak"),
    ("Will", "Carter"), ("Yuki", "Sato"), ("Zoe", "Martin"), ("Leo", "Fischer"),
)

STREETS: tuple[str, ...] = (
    "Maple Street", "Oak Avenue", "Harbor Road", "Elm Lane", "Cedar Court", "Station Road",
    "Hill Street", "Park Avenue", "River Walk", "Mill Lane", "Church Street", "Garden Row",
)

# name, kind, address
PLACES: tuple[tuple[str, str, str], ...] = (
    ("Central Station", "Train station", "1 Station Road"),
    ("City Museum", "Museum", "12 Park Avenue"),
    ("Blue Bottle Cafe", "Cafe", "48 Harbor Road"),
    ("Green Park", "Park", "3 Garden Row"),
    ("St. Mary Hospital", "Hospital", "77 Hill Street"),
    ("Riverside Mall", "Shopping mall", "200 River Walk"),
    ("Airport Terminal 2", "Airport", "5 Runway Drive"),
    ("Public Library", "Library", "9 Church Street"),
    ("Sunset Cinema", "Cinema", "31 Elm Lane"),
    ("Lakeside Gym", "Gym", "15 Mill Lane"),
    ("Old Town Bakery", "Bakery", "22 Cedar Court"),
    ("Harbor Seafood", "Restaurant", "60 Harbor Road"),
    ("Tech Hub Office", "Office", "101 Oak Avenue"),
    ("Pine Hotel", "Hotel", "8 Maple Street"),
)

RIDES: tuple[tuple[str, str, int], ...] = (  # option, description, price multiplier (x10)
    ("Standard", "Affordable rides", 10), ("Comfort", "Newer cars, extra legroom", 14),
    ("XL", "Rides for up to 6", 18), ("Green", "Electric vehicles", 12),
)

# name, category, price in cents, description
PRODUCTS: tuple[tuple[str, str, int, str], ...] = (
    ("USB-C cable", "Electronics", 999, "1 m braided charging cable"),
    ("Wireless earbuds", "Electronics", 4999, "Noise cancelling, 24 h battery"),
    ("Phone case", "Electronics", 1499, "Shockproof clear case"),
    ("Power bank", "Electronics", 2999, "10,000 mAh, fast charge"),
    ("Bluetooth speaker", "Electronics", 3999, "Waterproof portable speaker"),
    ("Desk lamp", "Home", 2499, "LED lamp with dimmer"),
    ("Coffee mug", "Home", 899, "Ceramic, 350 ml"),
    ("Throw pillow", "Home", 1799, "Soft velvet, 45 cm"),
    ("Scented candle", "Home", 1299, "Vanilla, 40 h burn time"),
    ("Water bottle", "Sports", 1599, "Insulated steel, 750 ml"),
    ("Yoga mat", "Sports", 2899, "Non-slip, 6 mm"),
    ("Running socks", "Sports", 1099, "Pack of 3 pairs"),
    ("Notebook", "Books", 599, "A5 dotted, 120 pages"),
    ("Cookbook", "Books", 2299, "100 weeknight recipes"),
    ("Mystery novel", "Books", 1399, "A bestselling thriller"),
    ("Board game", "Toys", 3499, "Strategy game for 2-4"),
    ("Puzzle 1000 pieces", "Toys", 1899, "Mountain landscape"),
)
CATEGORIES: tuple[str, ...] = ("Electronics", "Home", "Sports", "Books", "Toys")
COUPONS: dict[str, int] = {"SAVE10": 10, "WELCOME5": 5, "SPRING20": 20}  # code -> percent off

# title, artist, minutes:seconds
SONGS: tuple[tuple[str, str, str], ...] = (
    ("Blue Horizon", "The Tides", "3:41"), ("Midnight Drive", "Nova", "4:05"),
    ("Paper Planes", "Echo Park", "3:12"), ("Golden Hour", "Lumen", "3:55"),
    ("City Lights", "Nova", "4:20"), ("Slow Rain", "Amber Fields", "5:02"),
    ("Northern Star", "The Tides", "3:33"), ("Wild Heart", "Ruby Lane", "3:48"),
    ("Morning Coffee", "Echo Park", "2:58"), ("Electric Dreams", "Lumen", "4:11"),
    ("Silver Lining", "Ruby Lane", "3:27"), ("Ocean Eyes", "Amber Fields", "4:36"),
    ("Summer Nights", "Nova", "3:44"), ("Falling Leaves", "The Tides", "4:02"),
    ("Open Road", "Echo Park", "3:19"), ("Last Dance", "Lumen", "3:50"),
)

EVENT_TITLES: tuple[str, ...] = (
    "Team meeting", "Dentist appointment", "Lunch with Alice", "Yoga class", "Project review",
    "Birthday party", "Flight to Berlin", "Car service", "Book club", "Parent-teacher meeting",
    "Coffee with Bob", "Quarterly planning", "Piano lesson", "Doctor checkup",
)
TIMES: tuple[str, ...] = ("08:00", "09:00", "10:30", "12:00", "14:00", "15:30", "17:00", "19:00")
WEEKDAYS: tuple[str, ...] = ("Monday", "Tuesday", "Wednesday", "Thursday", "Friday", "Saturday", "Sunday")
MONTHS: tuple[str, ...] = ("January", "February", "March", "April", "May", "June", "July",
                           "August", "September", "October", "November", "December")

MAIL_SUBJECTS: tuple[tuple[str, str], ...] = (
    ("Invoice for March", "Please find the invoice attached. Payment is due in 14 days."),
    ("Weekend plans", "Are we still on for hiking on Saturday? Let me know."),
    ("Meeting notes", "Here are the notes from today's meeting. Action items are at the end."),
    ("Your order has shipped", "Good news! Your package is on its way and arrives Thursday."),
    ("Team offsite", "We are planning the offsite for next month. Please vote on a date."),
    ("Library books due", "Two of your library books are due back on Friday."),
    ("Dinner on Friday?", "I found a great new place near the harbor. Want to try it?"),
    ("Flight confirmation", "Your flight is confirmed. Check-in opens 24 hours before departure."),
    ("Photo album", "I uploaded the photos from the trip. Tell me your favourites!"),
    ("Rent reminder", "A friendly reminder that rent is due on the first of the month."),
)

NOTE_SEEDS: tuple[tuple[str, str], ...] = (
    ("Groceries", "Milk, eggs, bread, apples"), ("Gift ideas", "Scarf for Mum, book for Dad"),
    ("Packing list", "Passport, charger, sunglasses"), ("Ideas", "Start a herb garden"),
    ("Workout plan", "Mon run, Wed yoga, Fri gym"), ("Recipes to try", "Lentil soup, banana bread"),
    ("Books to read", "Dune, The Hobbit"), ("Wi-Fi password", "Ask the landlord"),
)

MESSAGE_LINES: tuple[str, ...] = (
    "Are you coming tonight?", "See you at 7!", "Thanks for yesterday", "Can you call me later?",
    "Running 10 minutes late", "Did you get my email?", "Happy birthday!", "Sounds good",
    "Where are we meeting?", "Lunch tomorrow?", "Got the tickets", "On my way",
)


PLACE_ADDRESSES = frozenset(p[2] for p in PLACES)


def street_address(number: int, street: str) -> str:
    """``NUMBER STREET``, the number moved up past any place's address: a person's or a home's
    address is nobody's business (searching it in Maps finds it, not a cinema there), and no
    extra random draw is taken, so the rest of the world is what the seed made it."""
    while f"{number} {street}" in PLACE_ADDRESSES:
        number += 1
    return f"{number} {street}"


def person_phone(i: int) -> str:
    """The phone number of catalog person ``i`` (``+1 555-01ii``)."""
    return f"+1 555-01{i:02d}"


def person_email(first: str, last: str) -> str:
    """The e-mail address ``first.last@example.com``, lower-case."""
    return f"{first.lower()}.{last.lower()}@example.com"


def price_text(cents: int) -> str:
    """A price in cents as dollars (``$12.05``)."""
    return f"${cents // 100}.{cents % 100:02d}"
